"""The plugin contract: hookspecs, the registry that loads plugins, the estimator and encoder protocols, presets'
metadata, and the scene with its declared channel (spec, warps, the observed view)."""
