"""Fitted encoders, shared between estimators and runs: fit once per scene, settings and seed, then load.

:class:`EncoderService` is what an estimator's ``context.encoders.get(name, context, settings=...)`` reaches. The key
of an encoder is the scene's content (its channel included), the encoder's name and format, its settings (the
registered defaults updated with the caller's) and the seed, plus empbench's version; the entry lives under
``$EMPBENCH_CACHE/encoders`` as an :class:`~empbench.base.cache.ArrayCache` entry (arrays and JSON, digest checked),
with provenance beside it (when and where it was fitted, in how long, on what data). The service remembers what it
fitted or loaded for the run's cost block (:attr:`EncoderService.used`), and counts the data an encoder was fitted on
into the run's transitions once, whether it was fitted now or loaded.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from typing import Any

from empbench.base.cache import ArrayCache, make_key
from empbench.base.errors import EmpbenchError
from empbench.contract.encoder import Encoder
from empbench.contract.estimator import FitContext
from empbench.contract.registry import empbench_version, get_plugins

NAMESPACE = "encoders"


def parse_encoder(spec: str) -> tuple[str, dict[str, Any]]:
    """``NAME`` or ``NAME:key=value,key=value`` (``empbench run --encoder``) -> (name, settings); values are read as
    JSON where they parse (numbers, true/false, lists), else kept as text. A malformed pair is refused naming it."""
    name, _, rest = spec.partition(":")
    if not name:
        raise EmpbenchError(f"--encoder {spec!r}: give an encoder name, e.g. pca or pca:d_z=16,source=resets")
    settings: dict[str, Any] = {}
    for pair in filter(None, rest.split(",")):
        key, eq, value = pair.partition("=")
        if not eq or not key:
            raise EmpbenchError(f"--encoder {spec!r}: {pair!r} is not key=value (e.g. pca:d_z=16,source=resets)")
        try:
            settings[key.strip()] = json.loads(value)
        except ValueError:
            settings[key.strip()] = value
    return name, settings


class EncoderService:
    """Fits, caches and loads registered encoders (see module docstring). ``use_cache=False`` fits every time."""

    def __init__(self, *, use_cache: bool = True) -> None:
        self.use_cache = use_cache
        self.used: list[dict[str, Any]] = []
        self._memo: dict[str, Encoder] = {}

    def get(self, name: str, context: FitContext, *, settings: Mapping[str, Any] | None = None,
            observation: str | None = None, seed: int | None = None) -> Encoder:
        """The encoder ``name`` on ``context.scene`` with ``seed`` (default ``context.seed``) and ``settings``, fitted
        now or loaded. ``observation``, when given, must be what the encoder reads."""
        info = get_plugins().encoder(name)
        if observation is not None and info.observation != observation:
            raise EmpbenchError(f"encoder {name!r} reads {info.observation}, but this estimator observes {observation}"
                                f"; pick an encoder of {observation} (`empbench estimators --all` lists them)")
        resolved = info.resolve(settings)
        scene, seed = context.scene, int(context.seed if seed is None else seed)
        key = make_key("encoder", name, info.format, empbench_version(), scene.content_hash, resolved, seed)
        record = {"encoder": name, "plugin": info.plugin, "settings": resolved, "key": key}
        cache = ArrayCache(NAMESPACE)
        encoder = self._memo.get(key)
        if encoder is not None:
            self.used.append({**record, "source": "memory"})
            return encoder
        hit = cache.get(key) if self.use_cache else None
        if hit is not None:
            meta = cache.meta(key)
            encoder = info.load(scene, hit, meta.get("encoder_meta", {}))
            for source, transitions in meta.get("data", {}).items():
                context.count_transitions(int(transitions), source=source)
            self.used.append({**record, "source": "cache", "fit_seconds": meta.get("fit_seconds"),
                              "fitted_utc": meta.get("provenance", {}).get("created_utc")})
        else:
            before = set(context.counted_sources)
            start = time.perf_counter()
            encoder = info.fit(scene, resolved, seed, context)
            seconds = time.perf_counter() - start
            data = {s: context.shared[s].transitions for s in context.counted_sources - before
                    if s in context.shared}
            arrays, encoder_meta = encoder.state()
            from empbench.running.provenance import provenance

            meta = {"encoder": name, "format": info.format, "scene": scene.name, "scene_hash": scene.content_hash,
                    "settings": resolved, "seed": seed, "fit_seconds": seconds, "data": data,
                    "encoder_meta": json.loads(json.dumps(encoder_meta)),
                    "provenance": provenance([], threads=context.threads)}
            if self.use_cache and arrays:  # an encoder with no state (identity) costs nothing to fit again
                cache.put(key, arrays, meta)
            self.used.append({**record, "source": "fit", "fit_seconds": seconds})
        self._memo[key] = encoder
        return encoder
