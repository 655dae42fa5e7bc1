"""The MJCF scenes shipped with empbench (loaded with importlib.resources)."""
