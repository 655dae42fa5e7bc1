"""Checkpoints as safetensors: tensors and string metadata only, never pickle.

:func:`read_tensors` is the one loader every learned estimator uses. A file that is not a well-formed
safetensors file (truncated, corrupted, a pickle renamed ``.safetensors``) raises :class:`CheckpointError`
naming the file; nothing in it is executed, because safetensors is a header of JSON plus raw tensor bytes.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from empbench.base import atomic
from empbench.base.errors import EmpbenchError


class CheckpointError(EmpbenchError, ValueError):
    """A checkpoint file could not be read as safetensors, or belongs to another estimator or preset."""


def write_tensors(path: str | Path, tensors: dict[str, Any], metadata: dict[str, str] | None = None) -> Path:
    """Write torch tensors (and string metadata) atomically as a safetensors file."""
    from safetensors.torch import save

    return atomic.write_bytes(path, save({k: v.contiguous() for k, v in tensors.items()}, metadata=metadata))


def read_tensors(path: str | Path) -> tuple[dict[str, Any], dict[str, str]]:
    """(tensors, metadata) of a safetensors file on the CPU; :class:`CheckpointError` if it is not one."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            metadata = dict(f.metadata() or {})
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types for every malformation
        raise CheckpointError(
            f"checkpoint {str(path)!r} is not a readable safetensors file ({type(exc).__name__}: {exc}); it may be "
            "truncated or not written by empbench. empbench never unpickles files; delete it to train afresh"
        ) from exc
    return tensors, metadata


# ------------------------------------------------------------------- what learned estimators store in one
def identity_metadata(*, estimator: str, observation: str, preset: Any, scene: Any, seed: int,
                      format_version: str) -> dict[str, str]:
    """The metadata that says whose checkpoint a file is (checked by :func:`check_identity`)."""
    return {"format": format_version, "estimator": estimator, "observation": observation,
            "preset": json.dumps(dataclasses.asdict(preset)), "scene": scene.name,
            "scene_hash": scene.content_hash, "seed": str(seed)}


def check_identity(path: str | Path, meta: Mapping[str, str], *, estimator: str, observation: str, preset: Any,
                   arch_fields: Iterable[str]) -> None:
    """Raise :class:`CheckpointError` unless ``meta`` belongs to this estimator, observation and architecture."""
    if meta.get("estimator") != estimator or meta.get("observation") != observation:
        raise CheckpointError(f"{path}: not a {estimator}[{observation}] checkpoint (metadata "
                              f"{meta.get('estimator')!r}/{meta.get('observation')!r})")
    saved = json.loads(meta["preset"])
    mine = json.loads(json.dumps(dataclasses.asdict(preset)))
    # a field the checkpoint predates had its default's meaning when it was written
    defaults = json.loads(json.dumps({f.name: f.default for f in dataclasses.fields(preset)
                                      if f.default is not dataclasses.MISSING}))
    bad = [a for a in arch_fields if saved.get(a, defaults.get(a)) != mine.get(a)]
    if bad:
        raise CheckpointError(f"{path}: checkpoint was written by preset {saved.get('name')!r}, whose {bad} differ "
                              f"from preset {preset.name!r}; load it with the same preset")


def training_tensors(model: Any, optimizers: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A model's parameters as ``model/<name>`` and each optimizer's state as ``<prefix>/<param>/<name>``, plus
    torch's global RNG state as ``torch_rng``: everything :func:`load_training_tensors` restores."""
    import torch

    out = {f"model/{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    for prefix, opt in (optimizers or {}).items():
        for i, state in opt.state_dict()["state"].items():
            for name, v in state.items():
                out[f"{prefix}/{i}/{name}"] = torch.as_tensor(v).detach().cpu().contiguous()
    out["torch_rng"] = torch.get_rng_state()
    return out


def load_training_tensors(tensors: Mapping[str, Any], model: Any, optimizers: Mapping[str, Any] | None = None,
                          *, device: Any = "cpu") -> None:
    """Restore what :func:`training_tensors` stored (the model unless it is None; an optimizer only where the file
    holds its state)."""
    import torch

    if model is not None:
        model.load_state_dict({k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")})
    for prefix, opt in (optimizers or {}).items():
        state: dict[int, dict[str, Any]] = {}
        for key, v in tensors.items():
            if key.startswith(prefix + "/"):
                _, i, name = key.split("/", 2)
                state.setdefault(int(i), {})[name] = v.to(device) if name != "step" else v
        if state:
            full = opt.state_dict()
            full["state"] = state
            opt.load_state_dict(full)
    if "torch_rng" in tensors:
        torch.set_rng_state(tensors["torch_rng"])


class CheckpointMixin:
    """``save_checkpoint`` / ``load_checkpoint`` for a torch estimator: safetensors only, identity metadata checked.

    The class sets ``checkpoint_name``, ``checkpoint_format`` and ``arch_fields`` and has ``model``, ``preset``,
    ``scene``, ``seed``, ``observation``, ``device`` and ``optimizer``; it may override :meth:`_optimizers` and
    add state with :meth:`_extra_tensors` / :meth:`_load_extra`."""

    checkpoint_name: str
    checkpoint_format: str
    arch_fields: tuple[str, ...]
    model: Any
    optimizer: Any
    preset: Any
    scene: Any
    seed: int
    observation: str
    device: Any

    def _optimizers(self) -> dict[str, Any]:
        return {"opt": self.optimizer}

    def _extra_tensors(self) -> dict[str, Any]:
        return {}

    def _load_extra(self, tensors: dict[str, Any], meta: dict[str, str], **options: Any) -> None:
        pass

    def _prepare_load(self, tensors: dict[str, Any], meta: dict[str, str]) -> None:
        """Called once the checkpoint is known to be this estimator's, before its tensors load: build what an
        unfitted estimator lacks (its model, a frozen encoder from the file's ``encoder/`` tensors)."""

    def _encoder_from(self, name: str, tensors: dict[str, Any], meta: dict[str, str]) -> Any:
        """The frozen encoder ``name`` rebuilt from a checkpoint's ``encoder/`` tensors and ``encoder_meta``."""
        from empbench.contract.registry import get_plugins

        arrays = {k.removeprefix("encoder/"): v.numpy() for k, v in tensors.items() if k.startswith("encoder/")}
        return get_plugins().encoder(name).load(self.scene, arrays, json.loads(meta.get("encoder_meta", "{}")))

    def save_checkpoint(self, path: str | Path, *, optimizer: bool = True, extra: dict[str, str] | None = None,
                        tensors: dict[str, Any] | None = None) -> Path:
        """Write the model (and optimizer) state atomically as safetensors (no pickle)."""
        meta = identity_metadata(estimator=self.checkpoint_name, observation=self.observation, preset=self.preset,
                                 scene=self.scene, seed=self.seed, format_version=self.checkpoint_format)
        meta.update(extra or {})
        out = training_tensors(self.model, self._optimizers() if optimizer else None)
        out.update(self._extra_tensors())
        out.update(tensors or {})
        return write_tensors(path, out, meta)

    def load_checkpoint(self, path: str | Path, *, optimizer: bool = False, **options: Any) -> dict[str, str]:
        """Load a checkpoint written by :meth:`save_checkpoint` (safetensors only); returns its metadata."""
        tensors, meta = read_tensors(path)
        check_identity(path, meta, estimator=self.checkpoint_name, observation=self.observation,
                       preset=self.preset, arch_fields=self.arch_fields)
        self._prepare_load(tensors, meta)
        load_training_tensors(tensors, self.model, self._optimizers() if optimizer else None, device=self.device)
        self._load_extra(tensors, meta, **options)
        self.model.eval()
        return meta
