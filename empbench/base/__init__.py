"""Utilities every layer uses: errors, atomic writes, deadlines, seeding and the on-disk array cache. Imports nothing
else of empbench."""
