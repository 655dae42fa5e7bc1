"""Plugin loading and the registries it fills.

The built-in providers are named by import path in :data:`DEFAULT_PLUGINS` (as llm's ``DEFAULT_PLUGINS``), so a
source tree works without being installed; third-party plugins are entry points in the ``empbench`` group. Both
go through the same hooks, one plugin at a time: a plugin that fails to import, fails pluggy's signature validation or
raises inside a hook is recorded in :attr:`PluginSystem.failures` under its name, and the others still load.
A third-party import or any hook that hangs is cut off after ``EMPBENCH_PLUGIN_TIMEOUT`` seconds (default 60; see
:mod:`empbench.base.deadline`) and recorded the same way.
Set ``EMPBENCH_DISABLE_PLUGIN_AUTOLOAD=1`` to load only the built-ins.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import os
import sys
import traceback
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import pluggy

from empbench.base.deadline import deadline
from empbench.base.errors import EmpbenchError, UnknownNameError
from empbench.contract import hookspecs
from empbench.contract.encoder import EncoderInfo
from empbench.contract.estimator import CAPABILITIES, OBSERVATIONS, EstimatorInfo
from empbench.contract.needs import Needs
from empbench.contract.presets import preset_infos

GROUP = "empbench"
DEFAULT_PLUGINS = {"scenes": "empbench.sim.scenes", "suite": "empbench.suite.plugin",
                   "metrics": "empbench.maths.metrics", "reference": "empbench_reference",
                   "analytic": "empbench_analytic", "encoders": "empbench_encoders", "latent": "empbench_latent",
                   "variational": "empbench_variational", "contrastive": "empbench_contrastive"}
SOURCE_PLUGINS = Path(__file__).resolve().parents[2] / "plugins"  # where a source tree keeps the built-ins
DISABLE_ENV = "EMPBENCH_DISABLE_PLUGIN_AUTOLOAD"
HOOKS = ("register_estimators", "register_encoders", "register_envs", "register_metrics")
TIMEOUT_ENV = "EMPBENCH_PLUGIN_TIMEOUT"
DEFAULT_TIMEOUT = 60.0


def plugin_timeout() -> float:
    """Seconds a plugin's import or one of its hooks may take (``$EMPBENCH_PLUGIN_TIMEOUT``, 0 = no limit)."""
    raw = os.environ.get(TIMEOUT_ENV, "").strip()
    if not raw:
        return DEFAULT_TIMEOUT
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not value >= 0:
        raise EmpbenchError(f"{TIMEOUT_ENV}={raw!r} must be a number of seconds >= 0 (0 for no limit)")
    return value


@dataclasses.dataclass(frozen=True)
class EnvInfo:
    name: str
    loader: Callable[[], Any]
    description: str
    plugin: str = "?"


@dataclasses.dataclass(frozen=True)
class MetricInfo:
    name: str
    fn: Callable[..., Any]
    description: str
    higher_is_better: bool | None
    plugin: str = "?"
    needs: Any = None  # an empbench.contract.needs.Needs: when the metric is defined (both landscapes varying if None)


@dataclasses.dataclass(frozen=True)
class PluginRecord:
    """One loaded (or failed) plugin, as ``empbench plugins`` lists it."""

    name: str
    distribution: str | None
    version: str | None
    hooks: tuple[str, ...]
    provides: tuple[str, ...] = ()
    error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class PluginSystem:
    """A pluggy manager plus the estimator / encoder / env / metric registries filled by its hooks."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(GROUP)
        self.pm.add_hookspecs(hookspecs)
        self.records: dict[str, PluginRecord] = {}
        self.estimators: dict[str, EstimatorInfo] = {}
        self.encoders: dict[str, EncoderInfo] = {}
        self.envs: dict[str, EnvInfo] = {}
        self.metrics: dict[str, MetricInfo] = {}

    # ------------------------------------------------------------------------------------------ loading
    def load_entry_points(self, *, builtins_only: bool | None = None) -> None:
        """Load the built-ins, then (unless ``builtins_only`` or ``$EMPBENCH_DISABLE_PLUGIN_AUTOLOAD``) every
        entry point of another distribution."""
        if builtins_only is None:
            builtins_only = os.environ.get(DISABLE_ENV, "").strip() not in ("", "0", "false", "no")
        timeout = plugin_timeout()
        sources: list[tuple[str, str, Callable[[str], Any], str | None, str | None]] = [
            (name, path, _import_builtin, "empbench", empbench_version()) for name, path in DEFAULT_PLUGINS.items()]
        if not builtins_only:
            sources += [(ep.name, ep.value, lambda _, ep=ep: ep.load(), ep.dist.name if ep.dist else None,  # type: ignore[misc]
                         ep.dist.version if ep.dist else None)
                        for ep in sorted(importlib.metadata.entry_points(group=GROUP), key=lambda e: e.name)
                        if ep.dist is None or ep.dist.name != "empbench"]
        for name, path, load, dist, version in sources:
            if name in self.records:
                continue
            try:  # the deadline guards against third-party imports that hang; the built-ins' own are only slow
                with deadline(None if dist == "empbench" else timeout, f"importing plugin {name!r} ({path})"):
                    plugin = load(path)
            except BaseException as exc:  # noqa: BLE001 - a broken plugin must not break the others
                if isinstance(exc, KeyboardInterrupt):
                    raise
                self._fail(name, dist, version, f"import failed: {type(exc).__name__}: {exc}")
                continue
            self.add_plugin(plugin, name=name, distribution=dist, version=version)

    def add_plugin(self, plugin: ModuleType | object, *, name: str, distribution: str | None = None,
                   version: str | None = None) -> PluginRecord:
        """Register one plugin object and run its hooks in isolation. Returns its record (error set on failure)."""
        try:
            self.pm.register(plugin, name=name)
        except Exception as exc:  # pluggy.PluginValidationError and friends
            return self._fail(name, distribution, version, f"invalid hook implementation: {exc}")
        hooks = tuple(h.name for h in (self.pm.get_hookcallers(plugin) or []))
        provides: list[str] = []
        errors: list[str] = []
        for hook_name, adder in (("register_estimators", self._add_estimator),
                                 ("register_encoders", self._add_encoder), ("register_envs", self._add_env),
                                 ("register_metrics", self._add_metric)):
            impl = next((i for i in getattr(self.pm.hook, hook_name).get_hookimpls() if i.plugin is plugin), None)
            if impl is None:
                continue
            added: list[str] = []

            def register(thing: str, *args: Any, _adder=adder, _added=added, **kwargs: Any) -> None:
                _adder(thing, *args, plugin_name=name, **kwargs)
                _added.append(thing)

            try:
                with deadline(plugin_timeout(), f"hook {hook_name} of plugin {name!r}"):
                    impl.function(register)
            except Exception as exc:  # noqa: BLE001
                errors.append(f"{hook_name} raised {type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}")
                for added_name in added:  # roll back half-finished registrations of this hook
                    for table in self._tables():
                        if added_name in table and table[added_name].plugin == name:
                            del table[added_name]
                continue
            provides.extend(f"{hook_name.removeprefix('register_')[:-1]}:{n}" for n in added)
        record = PluginRecord(name, distribution, version, hooks, tuple(provides),
                              "; ".join(errors) if errors else None)
        self.records[name] = record
        return record

    def remove_plugin(self, name: str) -> None:
        """Unregister a plugin and everything it registered."""
        plugin = self.pm.get_plugin(name)
        if plugin is not None:
            self.pm.unregister(plugin)
        for table in self._tables():
            for key in [k for k, v in table.items() if v.plugin == name]:
                del table[key]
        self.records.pop(name, None)

    def _fail(self, name: str, dist: str | None, version: str | None, error: str) -> PluginRecord:
        record = PluginRecord(name, dist, version, (), (), error)
        self.records[name] = record
        return record

    # ------------------------------------------------------------------------------------- registration
    def _tables(self) -> tuple[dict[str, Any], ...]:
        return self.estimators, self.encoders, self.envs, self.metrics

    def _add_estimator(self, name: str, factory: Callable[..., Any], *, plugin_name: str,
                       observation: str = "state", needs_simulator: bool = False,
                       presets: Iterable[Any] = ("default",), default_preset: str | None = None,
                       description: str = "", channel: str = "own", capabilities: Iterable[str] = (),
                       takes_encoder: bool = False) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"estimator {name!r}: observation must be one of {OBSERVATIONS}, got {observation!r}")
        try:
            infos = preset_infos(presets, channel=channel)
        except ValueError as exc:
            raise ValueError(f"estimator {name!r}: {exc}") from None
        if not infos:
            raise ValueError(f"estimator {name!r}: needs at least one preset")
        names = tuple(p.name for p in infos)
        default_preset = default_preset or names[0]
        if default_preset not in names:
            raise ValueError(f"estimator {name!r}: default preset {default_preset!r} not in {names}")
        capabilities = tuple(capabilities)
        if unknown := sorted(set(capabilities) - set(CAPABILITIES)):
            raise ValueError(f"estimator {name!r}: unknown capabilities {unknown}; known: {CAPABILITIES}")
        self._check_free(self.estimators, "estimator", name, plugin_name)
        self.estimators[name] = EstimatorInfo(name, factory, observation, bool(needs_simulator), infos,
                                              default_preset, description, plugin_name, capabilities,
                                              bool(takes_encoder))

    def _add_encoder(self, name: str, *, plugin_name: str, fit: Callable[..., Any], load: Callable[..., Any],
                     observation: str, settings: Any = None, description: str = "", format: str = "1") -> None:
        self._check_free(self.encoders, "encoder", name, plugin_name)
        self.encoders[name] = EncoderInfo(name, fit, load, observation, dict(settings or {}), description,
                                          str(format), plugin_name)

    def _add_env(self, name: str, loader: Callable[[], Any], *, plugin_name: str, description: str = "") -> None:
        self._check_free(self.envs, "env", name, plugin_name)
        self.envs[name] = EnvInfo(name, loader, description, plugin_name)

    def _add_metric(self, name: str, fn: Callable[..., Any], *, plugin_name: str, description: str = "",
                    higher_is_better: bool | None = None, needs: Any = None) -> None:
        self._check_free(self.metrics, "metric", name, plugin_name)
        if needs is not None and not isinstance(needs, Needs):
            raise EmpbenchError(f"metric {name!r} of plugin {plugin_name!r}: needs= must be an empbench.maths.metrics."
                                f"Needs (empbench.contract.needs), got {type(needs).__name__}")
        self.metrics[name] = MetricInfo(name, fn, description, higher_is_better, plugin_name,
                                        Needs() if needs is None else needs)

    @staticmethod
    def _check_free(table: dict[str, Any], kind: str, name: str, plugin_name: str) -> None:
        if not isinstance(name, str) or not name:
            raise ValueError(f"a {kind} name must be a non-empty string, got {name!r}")
        if name in table:
            raise ValueError(f"{kind} {name!r} is already registered by plugin {table[name].plugin!r}")

    # ------------------------------------------------------------------------------------------ lookups
    def estimator(self, name: str) -> EstimatorInfo:
        if name not in self.estimators:
            raise UnknownNameError("estimator", name, self.estimators)
        return self.estimators[name]

    def encoder(self, name: str) -> EncoderInfo:
        if name not in self.encoders:
            raise UnknownNameError("encoder", name, self.encoders)
        return self.encoders[name]

    def with_capability(self, capability: str) -> EstimatorInfo:
        """The estimator that declares ``capability`` (the first registered, built-ins first); an error naming the
        capability when none does."""
        found = [info for info in self.estimators.values() if capability in info.capabilities]
        if not found:
            failed = "; ".join(f"{n}: {r.error.splitlines()[0]}" for n, r in self.failures.items() if r.error)
            raise EmpbenchError(f"no installed estimator declares the {capability!r} capability"
                                + (f" (plugins that failed to load: {failed})" if failed else "")
                                + "; `empbench plugins` lists what is installed")
        return found[0]

    def reference(self) -> EstimatorInfo:
        """The estimator that provides the reference landscapes runs are scored against."""
        return self.with_capability("reference")

    def env(self, name: str) -> EnvInfo:
        if name not in self.envs:
            raise UnknownNameError("env", name, self.envs)
        return self.envs[name]

    def metric(self, name: str) -> MetricInfo:
        if name not in self.metrics:
            raise UnknownNameError("metric", name, self.metrics)
        return self.metrics[name]

    def headline(self, *, directed: bool = False) -> list[MetricInfo]:
        """The metrics tables and summaries show, in registration order (built-ins first); ``directed``: only
        those with a direction (higher or lower is better). The first directed one ranks rows."""
        return [m for m in self.metrics.values() if not directed or m.higher_is_better is not None]

    @property
    def failures(self) -> dict[str, PluginRecord]:
        return {k: r for k, r in self.records.items() if r.error}


def deferred(path: str, **fixed: Any) -> Callable[..., Any]:
    """A factory for ``module:callable`` that imports the module only when it is called, so listing plugins imports
    no torch: ``register("latent", deferred("empbench_latent.estimator:LatentEstimator", observation=...))``."""
    module, _, name = path.partition(":")

    def factory(*args: Any, **options: Any) -> Any:
        return getattr(importlib.import_module(module), name)(*args, **fixed, **options)

    factory.__name__ = f"{name}_factory"
    return factory


def lazy_exports(exports: dict[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that imports ``exports[name]`` (``module:attribute``) on first use."""

    def getattr_(name: str) -> Any:
        if name not in exports:
            raise AttributeError(name)
        module, _, attribute = exports[name].partition(":")
        return getattr(importlib.import_module(module), attribute)

    return getattr_


def empbench_version() -> str:
    """empbench's installed version ("0+unknown" in a source tree that is not installed)."""
    try:
        return importlib.metadata.version("empbench")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def _import_builtin(path: str) -> ModuleType:
    """Import a built-in plugin; in a source tree that is not installed, from its ``plugins/`` folder."""
    try:
        return importlib.import_module(path)
    except ModuleNotFoundError as exc:
        if exc.name != path.split(".")[0] or not SOURCE_PLUGINS.is_dir():
            raise
        sys.path.append(str(SOURCE_PLUGINS))
        return importlib.import_module(path)


_SYSTEM: PluginSystem | None = None


def get_plugins() -> PluginSystem:
    """The process-wide plugin system, loading the entry points on first use."""
    global _SYSTEM
    if _SYSTEM is None:
        system = PluginSystem()
        system.load_entry_points()
        _SYSTEM = system
    return _SYSTEM


def with_encoder(preset: Any, field: str, encoder: str | None, settings: Mapping[str, Any] | None,
                 **also: Any) -> Any:
    """A preset (a dataclass) with another representation under the same readout: its ``field`` set to the
    registered encoder ``encoder`` (an unknown name gets the registry's error, with suggestions), its
    ``encoder_settings`` to ``settings`` (the encoder's defaults are updated with them) and the fields ``also``;
    ``preset`` itself where ``encoder`` is None, or is the preset's own with no settings."""
    if encoder is None or (encoder == getattr(preset, field) and not settings):
        return preset
    return dataclasses.replace(preset, **{field: get_plugins().encoder(encoder).name},
                               encoder_settings=dict(settings or {}), **also)
