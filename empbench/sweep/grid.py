"""The grid of a sweep: which (estimator, env, preset, seed) cells to run, parsed from flags or a TOML file.

Syntax (flags and file alike):

* seeds: ``0-2``, ``0,3,5``, ``0-2+7`` (items are ``N`` or ``A-B``, separated by ``,`` or ``+``);
* estimators: a comma-separated list of ``NAME[:PRESET][@SEEDS]``, e.g. ``analytic,latent:cpu@0-2``. A preset
  after ``:`` overrides ``--preset`` for that estimator, seeds after ``@`` (``+``-separated) override ``--seeds``;
  without a preset a cell uses the estimator's own default preset;
* a TOML file (``--grid FILE``) has the same keys: ``estimators`` (a list of strings as above or of tables
  ``{name, preset, seeds}``), ``envs``, ``seeds`` (a string or a list of integers), ``preset``, and an optional
  ``[resources]`` table (``cpus``, ``gpus``, ``memory``) and ``device``.

The syntax of seeds and estimators, and its inverse (the command that re-creates a set of results), is
:mod:`empbench.running.cells`'. This module imports nothing heavy.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from empbench.running.cells import EstimatorSpec, GridError, format_seeds, parse_estimator, parse_seeds
from empbench.running.names import cell_key

_MEMORY = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([kmgt]i?b?|b)?\s*$", re.IGNORECASE)
def parse_memory(text: str | int | None) -> int | None:
    """``"4GB"`` / ``"512MiB"`` / ``2000000000`` -> bytes (powers of 1024 for every unit); None stays None."""
    if text is None or text == "":
        return None
    if isinstance(text, int) and not isinstance(text, bool):
        value, unit = float(text), "b"
    else:
        m = _MEMORY.match(str(text))
        if not m:
            raise GridError(f"--memory: cannot read {text!r}; write it like 4GB, 512MB or a number of bytes")
        value, unit = float(m.group(1)), (m.group(2) or "b").lower()
    scale = {"b": 1, "k": 1024, "m": 1024**2, "g": 1024**3, "t": 1024**4}[unit[0]]
    nbytes = int(value * scale)
    if nbytes <= 0:
        raise GridError(f"--memory must be more than 0 bytes, got {text!r}")
    return nbytes


@dataclasses.dataclass(frozen=True)
class Resources:
    """What each cell declares: CPUs (also its torch thread count), GPUs and memory in bytes (None: undeclared)."""

    cpus: float = 1.0
    gpus: float = 0.0
    memory: int | None = None

    def __post_init__(self) -> None:
        if not self.cpus > 0:
            raise GridError(f"--cpus must be > 0, got {self.cpus!r}")
        if self.gpus < 0:
            raise GridError(f"--gpus must be >= 0, got {self.gpus!r}")

    @property
    def threads(self) -> int:
        """Torch / OpenMP threads a cell uses: its CPUs, rounded up."""
        return max(1, int(-(-self.cpus // 1)))

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _split(text: str | Sequence[str] | None) -> list[str]:
    if text is None:
        return []
    items = [text] if isinstance(text, str) else list(text)
    return [part.strip() for item in items for part in str(item).split(",") if part.strip()]


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of the grid. ``key`` is unique in a sweep and names its leaderboard result file."""

    estimator: str
    env: str
    preset: str
    seed: int

    @property
    def key(self) -> str:
        return cell_key(self.env, self.estimator, self.preset, self.seed)

    @property
    def file_key(self) -> str:
        """``key`` as one file name."""
        return self.key.replace("/", "--")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """What the user asked for, before names are checked and default presets resolved."""

    estimators: tuple[EstimatorSpec, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...] = (0,)
    preset: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """A JSON form that :meth:`from_dict` reads back (stored in the manifest)."""
        return {"estimators": [str(e) for e in self.estimators], "envs": list(self.envs),
                "seeds": format_seeds(self.seeds), "preset": self.preset}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GridSpec:
        return build_grid(estimators=data.get("estimators"), envs=data.get("envs"), seeds=data.get("seeds"),
                          preset=data.get("preset"))

    def cells(self) -> list[Cell]:
        """Every cell, names checked against the installed plugins, default presets resolved, in a stable order."""
        from empbench.contract.registry import get_plugins
        from empbench.sim.scenes import is_path

        plugins = get_plugins()
        envs = []
        for env in self.envs:
            if is_path(env):
                path = Path(env).expanduser().resolve()
                if not path.is_file():
                    raise GridError(f"--envs: scene file {env!r} does not exist; pass a registered env name "
                                    "(see `empbench envs`) or the path of an MJCF file")
                envs.append(str(path))
            else:
                plugins.env(env)  # raises UnknownNameError with suggestions
                envs.append(env)
        out: list[Cell] = []
        for spec in self.estimators:
            info = plugins.estimator(spec.name)
            preset = info.resolve_preset(spec.preset or self.preset)
            for env in envs:
                for seed in spec.seeds or self.seeds:
                    out.append(Cell(info.name, env, preset, int(seed)))
        keys = Counter(c.key for c in out)
        dupes = [k for k, n in keys.items() if n > 1]
        if dupes:
            raise GridError(f"the grid names cell(s) {', '.join(dupes)} more than once; list each estimator/preset "
                            "once")
        return out


def build_grid(*, estimators: str | Sequence[Any] | None, envs: str | Sequence[str] | None,
               seeds: str | int | Sequence[int] | None = None, preset: str | None = None) -> GridSpec:
    """A GridSpec from flag values or file values (see module docstring)."""
    specs: list[EstimatorSpec] = []
    if isinstance(estimators, str) or estimators is None:
        specs = [parse_estimator(t) for t in _split(estimators)]
    else:
        for item in estimators:
            if isinstance(item, dict):
                unknown = set(item) - {"name", "preset", "seeds"}
                if unknown or "name" not in item:
                    raise GridError(f"estimator table {item!r} needs 'name' and may have 'preset' and 'seeds' "
                                    f"(unknown: {', '.join(sorted(unknown)) or 'none'})")
                s = item.get("seeds")
                specs.append(EstimatorSpec(str(item["name"]), item.get("preset"),
                                           tuple(parse_seeds(s, what=f"seeds of {item['name']!r}"))
                                           if s is not None else None))
            else:
                specs.extend(parse_estimator(t) for t in _split(str(item)))
    env_list = _split(envs)
    if not specs:
        raise GridError("the sweep names no estimator; pass --estimators NAME[,NAME...] (see `empbench "
                        "estimators`) or a --grid file with an 'estimators' list")
    if not env_list:
        raise GridError("the sweep names no env; pass --envs NAME[,NAME...] (see `empbench envs`) or a --grid "
                        "file with an 'envs' list")
    return GridSpec(tuple(specs), tuple(env_list), tuple(parse_seeds(seeds if seeds is not None else "0")),
                    preset or None)


GRID_FILE_KEYS = {"estimators", "envs", "seeds", "preset", "resources", "device"}


def load_grid_file(path: str | Path) -> dict[str, Any]:
    """The keys of a TOML grid file, checked (see module docstring)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise GridError(f"grid file {str(path)!r} cannot be read ({exc.strerror}); pass --grid FILE.toml") from exc
    except tomllib.TOMLDecodeError as exc:
        raise GridError(f"grid file {str(path)!r} is not valid TOML: {exc}") from exc
    unknown = set(data) - GRID_FILE_KEYS
    if unknown:
        raise GridError(f"grid file {str(path)!r} has unknown key(s) {', '.join(sorted(unknown))}; known keys: "
                        f"{', '.join(sorted(GRID_FILE_KEYS))}")
    res = data.get("resources", {})
    if not isinstance(res, dict) or set(res) - {"cpus", "gpus", "memory"}:
        raise GridError(f"grid file {str(path)!r}: [resources] may only set cpus, gpus and memory")
    return data


# ------------------------------------------------------------------------------------ results -> command
