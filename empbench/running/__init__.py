"""A run end to end: the runner, the run folder's life cycle, result records, and the fitted-encoder service."""
