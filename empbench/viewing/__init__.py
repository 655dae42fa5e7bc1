"""What a person looks at: Rerun recordings (the only module that imports rerun), the web viewer, landscape and
leaderboard figures."""
