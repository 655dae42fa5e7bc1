"""MuJoCo scenes as envs: built-in scene registration, offscreen rendering, Gymnasium envs and data collection."""
