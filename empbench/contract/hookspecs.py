"""The plugin contract: three register-callback hooks under the ``empbench`` project name.

A plugin is a module (or object) with functions marked ``@empbench.hookimpl``; it is found through the
``empbench`` entry-point group. Each hook receives a ``register`` callable and calls it once per thing it
provides, so one plugin may add several estimators, envs or metrics.
"""

from __future__ import annotations

from collections.abc import Callable

import pluggy

hookspec = pluggy.HookspecMarker("empbench")
hookimpl = pluggy.HookimplMarker("empbench")


@hookspec
def register_estimators(register: Callable[..., None]) -> None:
    """Register empowerment estimators.

    Call ``register(name, factory, *, observation, needs_simulator, presets, default_preset, description, channel,
    capabilities, takes_encoder)`` where ``factory(scene, *, preset, seed, device)`` returns an
    :class:`empbench.contract.estimator.Estimator`, ``observation`` is ``"state"`` or ``"pixels"`` (what
    ``evaluate`` receives), and ``needs_simulator`` says whether the estimator reads the simulator (derivatives,
    exact resets) rather than only experience. ``presets`` are names or :class:`empbench.contract.presets.PresetInfo`
    (tier, purpose, fit cost, channel); ``channel`` is what the estimator estimates where a preset says nothing
    (``"gaussian"``, ``"alphabet"`` or ``"own"``, the default); ``capabilities`` may hold ``"reference"``; with
    ``takes_encoder`` the factory also accepts ``encoder=NAME``.
    """


@hookspec
def register_encoders(register: Callable[..., None]) -> None:
    """Register encoders: representations of observations that estimators share, fitted once and cached.

    Call ``register(name, *, fit, load, observation, settings, description, format)`` where ``fit(scene,
    settings, seed, context)`` returns an :class:`empbench.contract.encoder.Encoder` and ``load(scene, arrays,
    meta)`` rebuilds one from what its ``state()`` returned (see :mod:`empbench.contract.encoder`).
    """


@hookspec
def register_envs(register: Callable[..., None]) -> None:
    """Register scenes (envs).

    Call ``register(name, loader, *, description)`` where ``loader()`` returns an
    :class:`empbench.contract.scene.Scene`.
    """


@hookspec
def register_metrics(register: Callable[..., None]) -> None:
    """Register scoring metrics.

    Call ``register(name, fn, *, description, higher_is_better, needs)`` where ``fn(inputs)`` takes a
    :class:`empbench.maths.metrics.MetricInputs` and returns a float or a dict of named floats, and ``needs`` (an
    :class:`empbench.maths.metrics.Needs`; default: both landscapes must vary) says where the metric is undefined:
    there it is not called, and it is recorded as null with the reason.
    """
