"""Tools for estimator authors: the contract checks (:func:`check_estimator`, :mod:`empbench.testing.checks`), the
pytest plugin (:mod:`empbench.testing.pytest_plugin`) and the plugin scaffold (:mod:`empbench.testing.scaffold`).

The checks load on first use, so that pytest loading the plugin imports nothing heavy."""

from empbench.contract.registry import lazy_exports

__all__ = ["RULES", "ConformanceError", "ConformanceReport", "Score", "check_estimator", "run_estimator",
           "score_estimator"]
__getattr__ = lazy_exports({name: f"empbench.testing.checks:{name}" for name in __all__})
