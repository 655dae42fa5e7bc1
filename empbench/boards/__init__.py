"""Leaderboards generated from result files."""
