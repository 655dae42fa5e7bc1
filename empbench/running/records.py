"""Typed result records: what a run, an RL run and a suite task write, and what every table and figure reads.

* :class:`RunRecord`: one estimator on one env (a run folder's ``metrics.json``, a leaderboard result file
  ``results/<env>/<estimator>/<preset>-seed<N>.json``);
* :class:`RLRecord`: empowerment as a PPO reward (``results/rl/<env>/<estimator>/<name>.json``);
* :class:`SuiteRecord`: one suite task's score (``suite/results/<task>/<estimator>/<preset>-seed<N>.json``).

Each has one :meth:`to_json`, one :meth:`from_json` and one :meth:`path`. :func:`record_into` writes a record into a
leaderboard folder under the folder's lock, and replaces a row already there only when it is the same measurement
(:data:`SETTINGS`), keeping the replaced row's provenance in the new row's ``history``.

Top-level fields are typed; the nested blocks (metrics, cost, provenance, ...) are dicts, because their keys come from
plugins (every registered metric) or grow with the cost accounting. A key a record does not know is kept in ``extra``
and written back, so older and newer files both load and nothing is dropped. :func:`load` reads any of them, or a
run folder, by its content.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from empbench.base import atomic
from empbench.base.errors import EmpbenchError
from empbench.base.locks import folder_lock
from empbench.running.names import cell_key, env_slug, rl_name

R = TypeVar("R", bound="Record")
LANDSCAPE_DIGITS = 6  # significant digits of a record's landscape thumbnail


class RecordError(EmpbenchError):
    """A result file that is not a record of its kind (a missing field, a file that is not JSON)."""


@dataclasses.dataclass(kw_only=True)
class Record:
    """The common reading and writing of the three record kinds."""

    KIND: ClassVar[str] = ""
    RUN_ONLY: ClassVar[tuple[str, ...]] = ()  # what a run folder's file holds and a leaderboard's leaves out
    extra: dict[str, Any] = dataclasses.field(default_factory=dict, repr=False)
    source: Path | None = dataclasses.field(default=None, repr=False, compare=False)  # the file or folder read
    # the rows this one replaced in its result file, newest first: each one's run id, command, commit, hardware
    # and time (see record_into)
    history: list[dict[str, Any]] | None = None

    def to_json(self) -> dict[str, Any]:
        """The record as its JSON file holds it (None fields left out, unknown keys kept)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name not in ("extra", "source") and getattr(self, f.name) is not None}
        return dict(sorted({**self.extra, **out}.items()))

    @classmethod
    def from_json(cls: type[R], data: dict[str, Any], *, source: Path | None = None) -> R:
        """The record of a parsed JSON object; a missing required field raises naming the file and the fields."""
        names = {f.name for f in dataclasses.fields(cls)} - {"extra", "source"}
        required = {f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
        missing = sorted(required - set(data))
        if missing:
            where = f" {source}" if source is not None else ""
            raise RecordError(f"{cls.KIND} record{where} lacks {', '.join(missing)}; it was not written by empbench "
                              "(or by an older version that wrote no such file); delete it or re-run that run")
        record = cls(**{k: v for k, v in data.items() if k in names},
                     extra={k: v for k, v in data.items() if k not in names})
        record.source = source
        return record

    @classmethod
    def read(cls: type[R], path: Path) -> R:
        """The record in a JSON file; an unreadable one raises naming it."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise RecordError(f"{cls.KIND} result {path} is unreadable ({exc}); delete it or re-run that run") from exc
        return cls.from_json(data, source=path)

    def path(self, root: Path) -> Path:
        raise NotImplementedError

    def leaderboard_json(self) -> dict[str, Any]:
        """What a leaderboard result file keeps of the record (no run-folder-only fields)."""
        return {k: v for k, v in self.to_json().items() if k not in self.RUN_ONLY}

    def save(self, root: Path) -> Path:
        """Write the record to its :meth:`path` under a leaderboards folder, atomically and under the folder's lock,
        over whatever is there (:func:`record_into` is the writer that checks and keeps a replaced row)."""
        with folder_lock(root, purpose=f"record {self.path(root)}", what="leaderboard folder"):
            return atomic.write_json(self.path(root), self.leaderboard_json())


@dataclasses.dataclass(kw_only=True)
class RunRecord(Record):
    """One estimator's run on one env, scored against the reference (see ``empbench run``)."""

    KIND: ClassVar[str] = "run"
    RUN_ONLY: ClassVar[tuple[str, ...]] = ("simulation", "estimate_range", "channel", "channel_overrides")

    run_id: str
    estimator: str
    env: str
    env_slug: str
    seed: int
    preset: str
    metrics: dict[str, Any]
    cost: dict[str, Any]
    reference: dict[str, Any]
    provenance: dict[str, Any]
    plugin: str | None = None
    observation: str | None = None
    needs_simulator: bool | None = None
    scene_hash: str | None = None
    device: str | None = None
    units: str = "nats"
    tier: str | None = None
    estimates: str | None = None  # the channel the preset estimates (gaussian, alphabet or own)
    encoder: str | None = None
    collapsed: bool | None = None  # the estimate is constant (empbench.maths.metrics.collapsed); None: not recorded
    region_means: dict[str, Any] | None = None
    estimator_report: dict[str, Any] | None = None
    grid: dict[str, Any] | None = None
    landscape: dict[str, Any] | None = None  # the estimate over the grid, rounded: the gallery's thumbnail
    landscape_from: dict[str, Any] | None = None  # a thumbnail borrowed from a later run of the same cell
    simulation: dict[str, Any] | None = None
    estimate_range: list[float] | None = None
    channel: dict[str, Any] | None = None
    channel_overrides: dict[str, Any] | None = None

    def path(self, root: Path) -> Path:
        """``ROOT/results/<env>/<estimator>/<preset>-seed<N>.json``."""
        return Path(root) / "results" / f"{cell_key(self.env_slug, self.estimator, self.preset, self.seed)}.json"

    # ------------------------------------------------------------------------------------ the landscape
    @property
    def run_dir(self) -> Path | None:
        """The run folder the record was read from (None for a leaderboard result file)."""
        return self.source if self.source is not None and self.source.is_dir() else None

    def arrays(self) -> dict[str, np.ndarray]:
        """The run folder's landscape.npz (estimate, reference, bounds, mask, axes) over the grid's shape; a
        leaderboard file has only the estimate (its thumbnail, rounded) and the grid's axes."""
        if self.run_dir is not None and (self.run_dir / "landscape.npz").is_file():
            with np.load(self.run_dir / "landscape.npz") as npz:
                return {k: npz[k] for k in npz.files}
        if not self.landscape:
            raise RecordError(f"run {self.run_id} stores no landscape (it predates stored thumbnails)")
        block = self.landscape
        axes = [np.linspace(lo, hi, int(n)) for lo, hi, n in block["axes"]]
        estimate = np.array([np.nan if v is None else v for v in block["estimate"]], dtype=float)
        return {"estimate": estimate.reshape([len(a) for a in axes]), "axes_names": np.array(block["labels"]),
                **{f"axis_{i}": a for i, a in enumerate(axes)}}

    @property
    def estimate(self) -> np.ndarray:
        """The estimate over the grid (NaN where it was not scored), in nats."""
        return self.arrays()["estimate"]

    def plot(self, path: str | Path | None = None) -> bytes:
        """The run's landscape figure (estimate | reference | affine-fitted difference where the run folder has
        them) as PNG bytes, written to ``path`` when given."""
        from empbench.contract.scene import Grid
        from empbench.viewing.figures import landscape_figure

        arrays = self.arrays()
        labels = tuple(str(s) for s in arrays["axes_names"])
        axes = tuple(arrays[f"axis_{i}"] for i in range(len(labels)))
        mask = arrays.get("scored", np.isfinite(arrays["estimate"]))
        grid = Grid(axes, labels, np.asarray(mask, dtype=bool))
        panels: dict[str, np.ndarray] = {k: arrays[k] for k in ("estimate", "reference", "error_affine") if k in arrays}
        png = landscape_figure(grid, panels,
                               title=f"{self.estimator} ({self.preset}) on {self.env}, seed {self.seed}")["png"]
        if path is not None:
            atomic.write_bytes(path, png)
        return png


@dataclasses.dataclass(kw_only=True)
class RLRecord(Record):
    """Empowerment as a PPO reward on one task (see ``empbench rl``)."""

    KIND: ClassVar[str] = "rl"
    RUN_ONLY: ClassVar[tuple[str, ...]] = ("channel",)

    run_id: str
    estimator: str
    env: str
    env_slug: str
    seed: int
    preset: str
    beta: float
    reward_source: str = "lookup"
    metrics: dict[str, Any]
    cost: dict[str, Any]
    provenance: dict[str, Any]
    kind: str = "rl"
    task: str | None = None
    plugin: str | None = None
    observation: str | None = None
    needs_simulator: bool | None = None
    scene_hash: str | None = None
    units: str = "nats"
    ppo_seed: int | None = None
    ppo_changes: dict[str, Any] | None = None
    beta_label: str | None = None
    intrinsic: str | None = None  # None in files written before the form was recorded: raw
    empowerment_max: float | None = None
    empowerment_offset: float | None = None
    headline: list[str] | None = None
    deterministic: dict[str, Any] | None = None
    episodes: list[Any] | None = None
    deterministic_episode: dict[str, Any] | None = None
    learning_curve: list[Any] | None = None
    source_block: dict[str, Any] | None = None
    ppo: dict[str, Any] | None = None
    channel: dict[str, Any] | None = None

    @classmethod
    def from_json(cls, data: dict[str, Any], *, source: Path | None = None) -> RLRecord:
        data = dict(data)
        if "source" in data:  # the reward source block ("source" names the file a record was read from)
            data["source_block"] = data.pop("source")
        return super().from_json(data, source=source)

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        if "source_block" in out:
            out["source"] = out.pop("source_block")
        return dict(sorted(out.items()))

    @property
    def form(self) -> str:
        """The intrinsic-reward form: ``raw`` (the paper's bonus, and every file written before forms) or
        ``penalty``."""
        return self.intrinsic or "raw"

    def path(self, root: Path) -> Path:
        """``ROOT/results/rl/<env>/<estimator>/<source>-<preset>[-<form>][-<changes>]-beta<B>-seed<S>[-ppo<N>].json``."""
        name = rl_name(self.reward_source, self.preset, self.form, self.ppo_changes, self.beta, self.seed,
                       self.ppo_seed)
        return Path(root) / "results" / "rl" / self.env_slug / self.estimator / f"{name}.json"


@dataclasses.dataclass(kw_only=True)
class SuiteRecord(Record):
    """One estimator's score on one suite task against its known truth (see ``empbench suite``)."""

    KIND: ClassVar[str] = "suite"
    SUBDIR: ClassVar[str] = "suite"

    task: str
    estimator: str
    preset: str
    seed: int
    truth: dict[str, Any]
    scores: dict[str, Any]
    estimate: list[float]
    reference: dict[str, Any]
    provenance: dict[str, Any]
    family: str | None = None
    variant: str | None = None
    plugin: str | None = None
    observation: str | None = None
    units: str = "nats"
    same_channel: bool | None = None
    dims: dict[str, Any] | None = None
    cost: dict[str, Any] | None = None
    run_id: str | None = None
    scene_hash: str | None = None

    def path(self, root: Path) -> Path:
        """``ROOT/suite/results/<task-slug>/<estimator>/<preset>-seed<N>.json``."""
        return suite_results(root) / env_slug(self.task) / self.estimator / f"{self.preset}-seed{self.seed}.json"


# ------------------------------------------------------------------------------- recording into a leaderboard
#: the fields that make two rows of one result file the same measurement (``a.b``: key b of block a). A row replaces
#: the one in its file only if every one of these that the recorded row has is equal; a field a recorded row lacks
#: (an older file) is not compared
SETTINGS: dict[str, tuple[str, ...]] = {
    "run": ("estimator", "env", "preset", "seed", "scene_hash", "estimates", "encoder", "device", "units",
            "grid.shape", "reference.preset", "reference.levels"),
    "rl": ("estimator", "env", "preset", "seed", "scene_hash", "reward_source", "intrinsic", "beta", "ppo_seed",
           "ppo_changes", "units"),
    "suite": ("task", "estimator", "preset", "seed", "scene_hash", "dims", "same_channel", "truth.kind",
              "reference.levels", "units"),
}
#: a field of a replaced row that describes another field: dropped (into the history) when the new row has that one
DESCRIBES = {"landscape_from": "landscape"}
HISTORY_FIELDS = ("run_id", "created_utc", "git_commit", "hardware", "command", "versions")


class RowConflict(EmpbenchError):
    """A result file holding a row of other settings than the one to record: it is not replaced."""


@dataclasses.dataclass
class Recorded:
    """What :func:`record_into` did: the result file, and the history entry and kept fields of a row it replaced."""

    path: Path
    replaced: dict[str, Any] | None = None
    kept: list[str] = dataclasses.field(default_factory=list)

    def describe(self) -> str:
        """One line for a row that replaced another ('' when none did)."""
        if self.replaced is None:
            return ""
        r = self.replaced
        hw = r.get("hardware") or {}
        made = ", ".join(str(x) for x in (f"run {r.get('run_id')}", f"commit {str(r.get('git_commit'))[:12]}",
                                         hw.get("cpu"), r.get("created_utc")) if x)
        kept = f"; kept its {', '.join(self.kept)}, which the new row lacks" if self.kept else ""
        return f"replaced {self.path} ({made}); its provenance is in the new row's history{kept}"


def _lookup(row: dict[str, Any], dotted: str) -> tuple[bool, Any]:
    value: Any = row
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            return False, None
        value = value[part]
    return True, value


def settings_difference(recorded: dict[str, Any], new: dict[str, Any], kind: str, *,
                        partial: bool = False) -> list[str]:
    """Each setting (:data:`SETTINGS`) in which ``new`` differs from the ``recorded`` row, as ``name: recorded !=
    new``. A setting the recorded row lacks is not compared; one ``new`` lacks is None, unless ``partial`` (a row
    planned before its run, which does not know every setting yet: those are not compared)."""
    out = []
    for name in SETTINGS[kind]:
        has_old, old = _lookup(recorded, name)
        has_new, value = _lookup(new, name)
        if not has_old or (partial and not has_new):
            continue
        if old != value:
            out.append(f"{name} {old!r} there, {value!r} here")
    return out


def conflict_message(path: Path, difference: list[str]) -> str:
    return (f"{path} holds a row made with other settings ({'; '.join(difference)}), so it is not replaced; delete "
            "that file to record this row there, or pass --leaderboard another folder")


def replacement_lines(replaced: list[str], refused: list[str]) -> list[str]:
    """The lines a sweep or suite prints after its table: every result file whose row was replaced, and every result
    not recorded because its file holds a row of other settings."""
    lines = []
    if replaced:
        lines.append(f"replaced {len(replaced)} result file(s), each by a row of the same preset, seed and settings:")
        lines += [f"  {line}" for line in replaced]
    if refused:
        lines.append(f"not recorded: {len(refused)} result(s), whose files hold rows of other settings:")
        lines += [f"  {line}" for line in refused]
    return lines


def check_replaceable(root: Path, path: Path, planned: dict[str, Any], kind: str) -> None:
    """Refuse now, before any work, a row whose result file holds one of other settings (``planned``: the settings
    known before the run)."""
    recorded = _existing(path)
    if recorded is None:
        return
    difference = settings_difference(recorded, planned, kind, partial=True)
    if difference:
        raise RowConflict(conflict_message(path, difference))


def _existing(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise RecordError(f"result {path} is unreadable ({exc}); it is not replaced: delete it to record this row "
                          "there") from exc
    if not isinstance(data, dict):
        raise RecordError(f"result {path} is not a record; it is not replaced: delete it to record this row there")
    return data


def record_into(root: Path, record: Record) -> Recorded:
    """Write ``record`` to its result file under the leaderboard folder ``root`` (atomically, under the folder's lock).

    A row already there is replaced only if it is the same measurement (every setting of :data:`SETTINGS` it has is
    equal, else :class:`RowConflict` names the difference). The new row keeps the fields the replaced one had and it
    lacks, and gets the replaced row's provenance (run id, commit, hardware, time, command) at the head of its
    ``history``. A row of the same run (same run id) is rewritten as it is."""
    root = Path(root)
    path = record.path(root)
    with folder_lock(root, purpose=f"record {path}", what="leaderboard folder"):
        recorded = _existing(path)
        row = record.leaderboard_json()
        if recorded is None or recorded.get("run_id") == row.get("run_id"):
            atomic.write_json(path, row)
            return Recorded(path)
        difference = settings_difference(recorded, row, record.KIND)
        if difference:
            raise RowConflict(conflict_message(path, difference))
        entry = {k: recorded["provenance"][k] for k in HISTORY_FIELDS[1:] if k in recorded.get("provenance", {})}
        entry = {"run_id": recorded.get("run_id"), **entry,
                 "replaced_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds")}
        kept = []
        for key, value in recorded.items():
            if key in row or key == "history":
                continue
            if DESCRIBES.get(key) in row:
                entry[key] = value
                continue
            row[key] = value
            kept.append(key)
        history = [entry, *(recorded.get("history") or [])]
        row["history"] = history
        atomic.write_json(path, dict(sorted(row.items())))
        record.history = history
    return Recorded(path, entry, kept)


def thumbnail(values: np.ndarray, axes: tuple[np.ndarray, ...], labels: tuple[str, ...]) -> dict[str, Any]:
    """The ``landscape`` entry of a result file: the estimate on the grid (C order over ``axes``, nats, 6
    significant digits, ``None`` where not finite) and each axis as ``[first, last, n]``."""
    vals = np.asarray(values, dtype=float).reshape([len(a) for a in axes])
    as_list = [None if not math.isfinite(v) else float(f"{v:.{LANDSCAPE_DIGITS}g}") for v in vals.ravel().tolist()]
    return {"axes": [[float(a[0]), float(a[-1]), int(len(a))] for a in axes], "labels": list(labels),
            "estimate": as_list}


def suite_results(root: Path) -> Path:
    """Where a leaderboards folder keeps its suite records."""
    return Path(root) / SuiteRecord.SUBDIR / "results"


def kind_of(data: dict[str, Any]) -> type[Record]:
    """Which record a parsed result file is, by its content."""
    if data.get("kind") == "rl":
        return RLRecord
    if "task" in data and "truth" in data:
        return SuiteRecord
    return RunRecord


def load(path: str | Path) -> Record:
    """The record at ``path``: a run folder (its metrics.json, the landscape beside it), or a result file of any
    kind. ``empbench.load`` is this."""
    path = Path(path)
    target = path / "metrics.json" if path.is_dir() else path
    if path.is_dir() and not target.is_file():
        error = path / "error.json"
        why = f"; the run failed: {json.loads(error.read_text()).get('error')}" if error.is_file() else ""
        raise RecordError(f"{path} has no metrics.json{why}")
    try:
        data = json.loads(target.read_text())
    except (OSError, ValueError) as exc:
        raise RecordError(f"{target} is not a readable result ({exc})") from exc
    return kind_of(data).from_json(data, source=path)


def read_all(paths: list[Path], kind: type[R]) -> list[R]:
    """The records of ``kind`` in these files, in order; an unreadable one raises naming it."""
    return [kind.read(p) for p in paths]


def run_records(root: Path) -> list[RunRecord]:
    """Every accuracy record under ``ROOT/results/<env>/<estimator>/``."""
    return read_all(sorted((Path(root) / "results").glob("*/*/*.json")), RunRecord)


def rl_records(root: Path) -> list[RLRecord]:
    """Every downstream record under ``ROOT/results/rl/``."""
    return read_all(sorted((Path(root) / "results" / "rl").glob("*/*/*.json")), RLRecord)


def suite_records(root: Path) -> list[SuiteRecord]:
    """Every suite record under ``ROOT/suite/results/``."""
    return read_all(sorted(suite_results(root).glob("*/*/*.json")), SuiteRecord)
