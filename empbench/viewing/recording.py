"""Rerun recordings of a benchmark run: the only module of empbench that imports :mod:`rerun`.

One :class:`Recording` writes one ``.rrd`` file through its own :class:`rerun.RecordingStream` (never the
global recording), so several recordings can be open in one process. What goes where::

    train/<name>                      training curves, rr.Scalars on the "step" timeline (log_scalars)
    <path>                            images, e.g. observations or reconstructions (log_image, static)
    landscape/<name>/image            colour-mapped landscape; x = first grid axis to the right,
                                      y = second grid axis upwards; masked cells grey (static)
    landscape/<name>/image/<traj>     trajectories drawn over that image, in its pixel coordinates
    landscape/<name>/values           the raw float landscape as rr.Tensor, dims named by the axis labels
    landscape/<name>/axes             markdown: axis ranges and labels, colour range, units (nats)
    metrics/<name>                    final metrics, static rr.Scalars
    summary                           markdown table of all metrics
    log                               rr.TextLog messages
    description                       the run's description, when one was given

A blueprint is stored in the file as the default layout (views whose entities never arrive simply stay empty),
chosen by the recording's :class:`Layout`: ``run`` (estimate | reference | error landscapes, training curves,
summary, log), ``rl`` (the agent's evaluation paths over the estimate, episode and evaluation curves) and
``comparison`` (several runs side by side, written by :func:`write_comparison`: one shared reference view per env,
one estimate and one error view per run or sweep cell). Each layout has its own application id, because the viewer
keeps one blueprint per application id.

Data reach the disk on :meth:`Recording.flush` (the stream is flushed and the file fsync'ed), so a run that
is killed leaves a file readable up to its last flush. :func:`read_recording` reads a file back (tests,
inspection); :func:`rerun_command` / :func:`open_in_viewer` open one in the Rerun viewer,
:func:`serve_web_command` serves files in the SDK's bundled web viewer (see :mod:`empbench.viewing.webview`).

Names given to the ``log_*`` methods may contain ``/`` to make a hierarchy; other characters that Rerun
reserves (spaces, ``:``, ``#`` ...) are escaped, and :func:`read_recording` reports the escaped path.
"""

from __future__ import annotations

import errno
import math
import os
import pathlib
import re
import shutil
import subprocess
import sys
import threading
import time
import uuid
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from numbers import Real
from types import TracebackType
from typing import Any, Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from empbench.base.errors import WriteError, is_write_fault

__all__ = [
    "LANDSCAPE_VIEWS",
    "LAYOUTS",
    "ComparedRun",
    "Layout",
    "Recording",
    "open_in_viewer",
    "read_recording",
    "rerun_command",
    "serve_web_command",
    "write_comparison",
]

APPLICATION_ID = "empbench"
TIMELINE = "step"
FLUSH_SECONDS = 2.0  # log_scalars flushes (and fsyncs) at most this long after the last flush
#: a recording is not started or flushed on a file system with less free space than this: rerun-sdk 0.41's file sink
#: can hang (in save, flush or at exit) when the disk fills while it writes, so empbench stops first, with ENOSPC
MIN_FREE_BYTES = 16 * 2**20
FLUSH_TIMEOUT = 120.0  # seconds a flush may take before the recording counts as failed (never an endless wait)
#: The landscapes the default blueprint lays out side by side (``landscape/<name>/image``).
LANDSCAPE_VIEWS: tuple[str, ...] = ("estimate", "reference", "error")
#: RGB of masked (or non-finite) landscape cells.
MASK_GREY = (128, 128, 128)
#: Diverging colour map used for ``signed=True`` landscapes when the caller keeps the default ``cmap``.
SIGNED_CMAP = "RdBu_r"
_DEFAULT_CMAP = "viridis"
#: The default blueprints a recording can store (see :class:`Layout`).
LAYOUTS: tuple[str, ...] = ("run", "rl", "comparison")
#: Name of the ``rl`` layout's view of the evaluation paths over the estimate.
RL_PATHS_VIEW = "agent paths over the estimate"


def _entity(*parts: str) -> str:
    """Entity path from ``/``-separated name parts, each part escaped; no leading slash."""
    pieces = [p for part in parts for p in str(part).split("/") if p]
    if not pieces:
        raise ValueError(f"empty entity path from {parts!r}")
    return rr.new_entity_path(pieces).lstrip("/")


def _run_blueprint() -> rrb.Blueprint:
    landscapes = [
        rrb.Spatial2DView(origin=f"landscape/{name}/image", name=name) for name in LANDSCAPE_VIEWS
    ]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Grid(*landscapes, grid_columns=len(landscapes), name="landscapes"),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="train", name="training"),
                _text_tabs(),
                column_shares=[2, 1],
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def _text_tabs() -> rrb.Tabs:
    return rrb.Tabs(
        rrb.TextDocumentView(origin="summary", name="summary"),
        rrb.TextLogView(origin="log", name="log"),
        rrb.TextDocumentView(origin="description", name="description"),
    )


def _rl_blueprint() -> rrb.Blueprint:
    """An ``rl`` run: the agent's evaluation paths drawn over the empowerment estimate, beside its curves."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(origin="landscape/estimate/image", name=RL_PATHS_VIEW),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin="train/episode", name="episodes"),
                    rrb.TimeSeriesView(origin="train/eval", name="evaluation"),
                ),
                column_shares=[1, 1],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="train", name="training"),
                _text_tabs(),
                column_shares=[2, 1],
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def _comparison_blueprint(layout: Layout) -> rrb.Blueprint:
    """Several runs side by side: one reference view per group (env) shared by its runs, then each run's estimate,
    then each run's error, the training curves of every run in one plot, and one summary table."""
    tops = [rrb.Spatial2DView(origin=_entity("landscape", g, "reference", "image"), name=f"{g}: reference")
            for g in layout.groups]
    estimates = [rrb.Spatial2DView(origin=_entity("landscape", c, "estimate", "image"), name=c)
                 for c in layout.cells]
    errors = [rrb.Spatial2DView(origin=_entity("landscape", c, "error", "image"), name=f"{c}: error")
              for c in layout.cells]
    columns = min(len(tops) + len(estimates), 4)
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Grid(*tops, *estimates, grid_columns=columns, name="reference and estimates"),
            rrb.Grid(*errors, grid_columns=min(len(errors), 4), name="errors (affine-fitted estimate - reference)"),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="train", name="training (every run)"),
                rrb.Tabs(rrb.TextDocumentView(origin="summary", name="summary"),
                         rrb.TextLogView(origin="log", name="log")),
                column_shares=[2, 1],
            ),
            row_shares=[3, 2, 2],
        ),
        collapse_panels=False,
    )


@dataclass(frozen=True)
class Layout:
    """Which default blueprint a recording stores: ``run`` (estimate | reference | error, curves, summary), ``rl``
    (the agent's paths over the estimate) or ``comparison`` (``groups`` share a reference view; one estimate and one
    error view per name in ``cells``, as logged by :func:`write_comparison`)."""

    kind: str = "run"
    groups: tuple[str, ...] = ()
    cells: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in LAYOUTS:
            raise ValueError(f"unknown recording layout {self.kind!r}; one of {', '.join(LAYOUTS)}")

    @property
    def application_id(self) -> str:
        # the viewer keeps one blueprint per application id: each layout gets its own, so runs of different kinds
        # opened together do not overwrite each other's layout
        return APPLICATION_ID if self.kind == "run" else f"{APPLICATION_ID}-{self.kind}"

    def blueprint(self) -> rrb.Blueprint:
        if self.kind == "rl":
            return _rl_blueprint()
        if self.kind == "comparison":
            return _comparison_blueprint(self)
        return _run_blueprint()


def _as_uint8_image(image: np.ndarray) -> np.ndarray:
    """HxW, HxWx1, HxWx3 or HxWx4 image as uint8 (HxWx1 squeezed); floats are taken to lie in [0, 1]."""
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (3, 4)):
        raise ValueError(f"expected an HxW, HxWx1, HxWx3 or HxWx4 image, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"empty image of shape {arr.shape}")
    if arr.dtype == np.uint8:
        return np.ascontiguousarray(arr)
    if arr.dtype == np.bool_:
        return arr.astype(np.uint8) * 255
    if np.issubdtype(arr.dtype, np.floating):
        return (np.clip(np.nan_to_num(arr, nan=0.0), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if np.issubdtype(arr.dtype, np.integer):
        return np.clip(arr, 0, 255).astype(np.uint8)
    raise TypeError(f"unsupported image dtype {arr.dtype}")


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _is_number(v: object) -> bool:
    return isinstance(v, Real | np.number) and not isinstance(v, bool | np.bool_)


class Recording:
    """One run's Rerun recording, streamed to an ``.rrd`` file.

    Satisfies :class:`empbench.contract.estimator.Recorder` (``log_scalars`` / ``log_image``). Use as a context
    manager or call :meth:`close`; logging after ``close`` raises :class:`RuntimeError`.

    Attributes:
        path: where the ``.rrd`` file is written.
        run_id: the run this recording belongs to (also the recording's name in the viewer).
        recording_id: the Rerun recording id (unique per ``Recording``, so reruns never merge in the viewer).
        skipped_nonfinite: how many non-finite values ``log_scalars`` and ``log_metrics`` dropped.
    """

    path: pathlib.Path
    run_id: str
    recording_id: str
    skipped_nonfinite: int

    def __init__(self, path: str | os.PathLike[str], *, run_id: str, description: str = "",
                 layout: Layout | str = "run") -> None:
        """Create parent folders, open the file sink and store the default blueprint of ``layout`` in it."""
        self.path = pathlib.Path(path)
        self.run_id = str(run_id)
        self.recording_id = f"{self.run_id}-{uuid.uuid4().hex[:12]}"
        self.skipped_nonfinite = 0
        self._closed = False
        self._last_flush = time.monotonic()
        self._lock = threading.Lock()
        self.layout = layout if isinstance(layout, Layout) else Layout(layout)
        self._rec = rr.RecordingStream(application_id=self.layout.application_id, recording_id=self.recording_id)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._check_space()
            self._rec.save(self.path, default_blueprint=self.layout.blueprint())
        except OSError as exc:
            raise (WriteError.of(exc, self.path) if is_write_fault(exc) else exc) from exc
        except RuntimeError as exc:  # rerun's file sink: "Failed to write: No space left on device (os error 28)"
            raise self._sink_error(exc) from exc
        self._rec.send_recording_name(self.run_id)
        if description:
            self._rec.log("description", rr.TextDocument(description, media_type=rr.MediaType.MARKDOWN),
                          static=True)

    # -- helpers -------------------------------------------------------------------------------------

    def _stream(self) -> rr.RecordingStream:
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")
        return self._rec

    # -- the Recorder protocol -----------------------------------------------------------------------

    def log_scalars(self, step: int, values: Mapping[str, float], *, prefix: str = "train") -> None:
        """Log each value as ``rr.Scalars`` at ``{prefix}/{name}`` at ``step`` on the "step" timeline.

        Non-finite values (nan, ±inf) are skipped and counted in :attr:`skipped_nonfinite`.
        """
        rec = self._stream()
        rec.set_time(TIMELINE, sequence=int(step))
        for name, value in values.items():
            try:
                x = float(value)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"scalar {name!r} = {value!r} is not a number") from exc
            if not math.isfinite(x):
                self.skipped_nonfinite += 1
                continue
            rec.log(_entity(prefix, name), rr.Scalars(x))
        if time.monotonic() - self._last_flush >= FLUSH_SECONDS:  # a killed run loses at most these seconds
            self.flush()

    def log_image(self, path: str, image: np.ndarray) -> None:
        """Log an image (uint8 HxWx3, HxWx4, HxWx1 or HxW; floats in [0, 1] are converted) at ``path``, static."""
        arr = _as_uint8_image(image)
        color_model: Literal["L", "RGB", "RGBA"] = "L" if arr.ndim == 2 else ("RGB" if arr.shape[2] == 3 else "RGBA")
        self._stream().log(_entity(path), rr.Image(arr, color_model=color_model), static=True)

    # -- landscapes ----------------------------------------------------------------------------------

    def log_landscape(
        self,
        name: str,
        values: np.ndarray,
        *,
        axes: tuple[np.ndarray, np.ndarray],
        labels: tuple[str, str],
        mask: np.ndarray | None = None,
        cmap: str = _DEFAULT_CMAP,
        vmin: float | None = None,
        vmax: float | None = None,
        signed: bool = False,
        units: str = "nats",
    ) -> None:
        """Log a 2-D landscape under ``landscape/{name}/`` (all static).

        ``values`` has shape ``(len(axes[0]), len(axes[1]))``; the first axis is drawn horizontally (x, to
        the right) and the second vertically (y, upwards). ``mask`` (same shape, True = the cell counts, as
        in :class:`empbench.contract.scene.Grid`) greys out the other cells, as are non-finite values.

        Writes ``image`` (colour-mapped ``rr.Image``, H = len(axes[1]) rows, W = len(axes[0]) columns),
        ``values`` (the raw floats as ``rr.Tensor``, dims named by ``labels``) and ``axes`` (markdown with
        the axis ranges, labels, colour range and units). The colour range defaults to the finite unmasked
        values; ``signed=True`` centres a diverging map (``RdBu_r`` unless ``cmap`` is given) at 0.
        """
        import matplotlib  # local: only needed here, and slow-ish to import

        vals = np.asarray(values, dtype=np.float64)
        ax0, ax1 = (np.asarray(a, dtype=np.float64).ravel() for a in axes)
        if vals.shape != (len(ax0), len(ax1)):
            raise ValueError(f"landscape {name!r}: values shape {vals.shape} != (len(axes[0]), len(axes[1])) "
                             f"= {(len(ax0), len(ax1))}")
        if len(labels) != 2:
            raise ValueError(f"landscape {name!r}: need two axis labels, got {labels!r}")
        valid = np.isfinite(vals)
        if mask is not None:
            m = np.asarray(mask, dtype=bool)
            if m.shape != vals.shape:
                raise ValueError(f"landscape {name!r}: mask shape {m.shape} != values shape {vals.shape}")
            valid &= m
        shown = vals[valid]
        if signed:
            if cmap == _DEFAULT_CMAP:
                cmap = SIGNED_CMAP
            if vmin is None and vmax is None:
                lim = float(np.max(np.abs(shown))) if shown.size else 1.0
            else:
                lim = max(abs(float(v)) for v in (vmin, vmax) if v is not None)
            lo, hi = -lim, lim
        else:
            lo = float(vmin) if vmin is not None else (float(shown.min()) if shown.size else 0.0)
            hi = float(vmax) if vmax is not None else (float(shown.max()) if shown.size else 1.0)
        if not hi > lo:  # constant landscape (or a degenerate range given): any non-empty range will do
            lo, hi = (-1.0, 1.0) if signed else (lo - 0.5, lo + 0.5)
        t = np.clip((np.where(valid, vals, lo) - lo) / (hi - lo), 0.0, 1.0)
        rgb = matplotlib.colormaps[cmap](t, bytes=True)[..., :3]
        rgb[~valid] = MASK_GREY
        # (x, y) indexing -> picture rows: row 0 is the top = the largest y.
        picture = np.ascontiguousarray(np.transpose(rgb, (1, 0, 2))[::-1])

        base = _entity("landscape", name)
        rec = self._stream()
        rec.log(f"{base}/image", rr.Image(picture, color_model="RGB"), static=True)
        rec.log(f"{base}/values", rr.Tensor(vals, dim_names=[str(labels[0]), str(labels[1])]), static=True)

        def axis_row(which: str, label: str, ax: np.ndarray, direction: str) -> str:
            lo_a, hi_a = (_fmt(ax[0]), _fmt(ax[-1])) if len(ax) else ("-", "-")
            return f"| {which} | {label} | {lo_a} | {hi_a} | {len(ax)} | {direction} |"

        n_grey = int((~valid).sum())
        doc = "\n".join([
            f"# Landscape `{name}`",
            "",
            "| axis | label | first | last | cells | drawn |",
            "| --- | --- | --- | --- | --- | --- |",
            axis_row("x (values axis 0)", str(labels[0]), ax0, "left → right"),
            axis_row("y (values axis 1)", str(labels[1]), ax1, "bottom → top"),
            "",
            f"Values in **{units}**. Colour map `{cmap}` over [{_fmt(lo)}, {_fmt(hi)}] {units}"
            + (" (diverging, centred at 0)." if signed else "."),
            f"Grey: {n_grey} of {vals.size} cells masked out or non-finite.",
            (f"Finite shown values: min {_fmt(shown.min())}, max {_fmt(shown.max())}, "
             f"mean {_fmt(shown.mean())} {units}." if shown.size else "No finite shown values."),
            "",
            f"Raw values: tensor `{base}/values`, shape {vals.shape}, dims ({labels[0]}, {labels[1]}).",
        ])
        rec.log(f"{base}/axes", rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_profile(self, name: str, xs: np.ndarray, values: np.ndarray, *, label: str, unit: str = "",
                    mask: np.ndarray | None = None, units: str = "nats", colour: str = "#0072B2") -> None:
        """Log a 1-D landscape under ``landscape/{name}/`` (all static): ``profile``, a bar chart of ``values``
        against the coordinate ``xs`` (masked or non-finite states as NaN, drawn as gaps), ``values`` (the raw floats,
        ``rr.Tensor`` over the coordinate) and ``axes`` (markdown: the coordinate, its range and unit). ``colour``
        is the bars' colour (hex)."""
        xs = np.asarray(xs, dtype=np.float64).ravel()
        vals = np.asarray(values, dtype=np.float64).ravel()
        if vals.shape != xs.shape:
            raise ValueError(f"profile {name!r}: {vals.size} values for {xs.size} coordinates")
        valid = np.isfinite(vals) & (np.ones_like(vals, dtype=bool) if mask is None else np.asarray(mask, bool))
        base = _entity("landscape", name)
        rec = self._stream()
        rgb = tuple(int(colour.lstrip("#")[k: k + 2], 16) for k in (0, 2, 4))
        rec.log(f"{base}/profile", rr.BarChart(np.where(valid, vals, np.nan), abscissa=xs, color=rgb),
                static=True)
        rec.log(f"{base}/values", rr.Tensor(vals, dim_names=[label]), static=True)
        shown = vals[valid]
        doc = "\n".join([
            f"# Landscape `{name}` (1-D)", "",
            f"x: **{label}**{f' ({unit})' if unit else ''}, {_fmt(xs[0])} to {_fmt(xs[-1])}, {xs.size} states; "
            f"y: the value in **{units}**.",
            (f"Shown values: min {_fmt(shown.min())}, max {_fmt(shown.max())}, mean {_fmt(shown.mean())} {units}; "
             f"{int((~valid).sum())} state(s) masked out or non-finite." if shown.size else "No finite shown values."),
        ])
        rec.log(f"{base}/axes", rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_trajectory(
        self,
        name: str,
        points: np.ndarray,
        *,
        axes: tuple[np.ndarray, np.ndarray],
        landscape: str | None = None,
    ) -> None:
        """Draw ``(n, 2)`` states (in axis units) as a line strip plus points, static.

        Coordinates are mapped to the pixel coordinates of a landscape image over the same (evenly spaced)
        ``axes``, so the trajectory overlays ``landscape/{landscape}/image`` when ``landscape`` is given
        (entity ``landscape/{landscape}/image/{name}``), else it goes to ``trajectories/{name}``. The strip
        is broken at non-finite points and at jumps of more than half the grid's extent (wrapped angles).
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"trajectory {name!r}: expected (n, 2) points, got shape {pts.shape}")
        ax0, ax1 = (np.asarray(a, dtype=np.float64).ravel() for a in axes)
        if not len(ax0) or not len(ax1):
            raise ValueError(f"trajectory {name!r}: empty axes")

        def to_pixels(v: np.ndarray, ax: np.ndarray) -> np.ndarray:
            if len(ax) == 1 or ax[-1] == ax[0]:
                return np.full_like(v, 0.5)
            return 0.5 + (v - ax[0]) / (ax[-1] - ax[0]) * (len(ax) - 1)

        px = to_pixels(pts[:, 0], ax0)
        py = len(ax1) - to_pixels(pts[:, 1], ax1)  # y grows upwards, image rows grow downwards
        pix = np.stack([px, py], axis=1)
        finite = np.isfinite(pix).all(axis=1)

        strips: list[np.ndarray] = []
        current: list[np.ndarray] = []
        for i in range(len(pix)):
            if not finite[i]:
                if len(current) > 1:
                    strips.append(np.array(current))
                current = []
                continue
            if current:
                d = np.abs(pix[i] - current[-1])
                if d[0] > len(ax0) / 2 or d[1] > len(ax1) / 2:
                    if len(current) > 1:
                        strips.append(np.array(current))
                    current = []
            current.append(pix[i])
        if len(current) > 1:
            strips.append(np.array(current))

        entity = (_entity("landscape", landscape, "image", name) if landscape is not None
                  else _entity("trajectories", name))
        rec = self._stream()
        rec.log(entity,
                rr.LineStrips2D(strips, radii=0.08, colors=(255, 255, 255)),
                rr.Points2D(pix[finite], radii=0.18, colors=(255, 64, 32)),
                static=True)

    # -- results and text ----------------------------------------------------------------------------

    def log_metrics(self, metrics: Mapping[str, Any]) -> None:
        """Log every finite number as a static ``rr.Scalars`` at ``metrics/{name}`` and a markdown table at
        ``summary`` listing all metrics (non-numbers and non-finite values included, as text)."""
        rec = self._stream()
        rows = ["| metric | value |", "| --- | --- |"]
        for name, value in metrics.items():
            if _is_number(value):
                x = float(value)
                if math.isfinite(x):
                    rec.log(_entity("metrics", name), rr.Scalars(x), static=True)
                else:
                    self.skipped_nonfinite += 1
                text = _fmt(x) if isinstance(value, float | np.floating) else str(value)
            else:
                text = str(value)
            rows.append(f"| {str(name).replace('|', '/')} | {text.replace('|', '/')} |")
        doc = f"# Run `{self.run_id}`\n\nValues in nats where a unit applies.\n\n" + "\n".join(rows)
        rec.log("summary", rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_document(self, path: str, markdown: str) -> None:
        """Log a static markdown document at ``path``."""
        self._stream().log(_entity(path), rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_text(self, message: str, *, level: str = "INFO") -> None:
        """Log a message as ``rr.TextLog`` at ``log`` (at the last step set by :meth:`log_scalars`)."""
        self._stream().log("log", rr.TextLog(str(message), level=str(level).upper()))

    # -- lifetime ------------------------------------------------------------------------------------

    def flush(self) -> None:
        """Push everything logged so far into the file and fsync it, so it survives a killed process.

        A no-op after :meth:`close`."""
        if self._closed:
            return
        try:
            self._check_space()
            self._rec.flush(timeout_sec=FLUSH_TIMEOUT)
        except WriteError:
            self.close()  # with the space left: nothing stays buffered for rerun to write at exit
            raise
        except RuntimeError as exc:  # the file sink stopped (a full disk, an I/O error): nothing more reaches the file
            self._closed = True
            raise self._sink_error(exc) from exc
        self._fsync()
        self._last_flush = time.monotonic()

    def _check_space(self) -> None:
        """Raise ENOSPC as a WriteError when the recording's file system has less than MIN_FREE_BYTES free."""
        try:
            stat = os.statvfs(self.path.parent)
        except OSError:
            return
        free = stat.f_bavail * stat.f_frsize
        if free < MIN_FREE_BYTES:
            why = (f"{os.strerror(errno.ENOSPC)} ({free / 2**20:.1f} MiB free; a recording needs "
                   f"{MIN_FREE_BYTES // 2**20} MiB)")
            raise WriteError(self.path, OSError(errno.ENOSPC, why))

    def _fsync(self) -> None:
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError as exc:
            if is_write_fault(exc):  # fsync is where a failed write-back (EIO, ENOSPC) shows
                raise WriteError(self.path, exc) from exc
        finally:
            os.close(fd)

    def _sink_error(self, exc: RuntimeError) -> WriteError:
        """The write fault behind an error of rerun's file sink: the OS error it names, else (the sink thread died
        without saying) no space when the file system has none left, else an I/O error."""
        found = re.search(r"os error (\d+)", str(exc))
        if found:
            code = int(found.group(1))
        else:
            try:
                stat = os.statvfs(self.path.parent)
                code = errno.ENOSPC if stat.f_bavail == 0 else errno.EIO
            except OSError:
                code = errno.EIO
        return WriteError(self.path, OSError(code, os.strerror(code)))

    def close(self) -> None:
        """Flush, write the file's footer and disconnect. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._rec.flush(timeout_sec=FLUSH_TIMEOUT)
            self._rec.disconnect()
        except RuntimeError as exc:
            raise self._sink_error(exc) from exc
        self._fsync()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._closed

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Recording({str(self.path)!r}, run_id={self.run_id!r}{', closed' if self._closed else ''})"


# -- several runs side by side -------------------------------------------------------------------------

@dataclass(frozen=True)
class ComparedRun:
    """One run of a side-by-side comparison (see :func:`write_comparison`).

    ``label`` names its views (unique in the comparison); runs with the same ``group`` (their env) share one
    reference view, taken from the first of them. ``landscapes`` maps ``estimate``, ``error`` and (for at least one
    run of a group) ``reference`` to ``(len(axes[0]), len(axes[1]))`` arrays; ``curves`` maps a training-curve name to
    its ``(step, value)`` points; ``metrics`` are the numbers of the summary table.
    """

    label: str
    group: str
    axes: tuple[np.ndarray, np.ndarray]
    labels: tuple[str, str]
    landscapes: Mapping[str, np.ndarray]
    mask: np.ndarray | None = None
    metrics: Mapping[str, float] = field(default_factory=dict)
    curves: Mapping[str, Sequence[tuple[int, float]]] = field(default_factory=dict)


def write_comparison(path: str | os.PathLike[str], runs: Sequence[ComparedRun], *, title: str = "") -> Recording:
    """Write one recording that shows ``runs`` side by side (the ``comparison`` layout) and close it.

    Entities: ``landscape/<group>/reference``, ``landscape/<label>/estimate`` and ``.../error``, the curves at
    ``train/<label>/<name>``, and one ``summary`` table with a row per run.
    """
    if not runs:
        raise ValueError("write_comparison needs at least one run")
    labels = [r.label for r in runs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"compared runs need unique labels, got {labels}")
    groups = tuple(dict.fromkeys(r.group for r in runs))
    rec = Recording(path, run_id="comparison", description=title,
                    layout=Layout("comparison", groups=groups, cells=tuple(labels)))
    with rec:
        for group in groups:
            first = next((r for r in runs if r.group == group and "reference" in r.landscapes), None)
            if first is not None:
                rec.log_landscape(f"{group}/reference", first.landscapes["reference"], axes=first.axes,
                                  labels=first.labels, mask=first.mask)
        for r in runs:
            for name in ("estimate", "error"):
                if name in r.landscapes:
                    rec.log_landscape(f"{r.label}/{name}", r.landscapes[name], axes=r.axes, labels=r.labels,
                                      mask=r.mask, signed=name == "error")
            by_step: dict[int, dict[str, float]] = {}
            for name, points in r.curves.items():
                for step, value in points:
                    by_step.setdefault(int(step), {})[f"{r.label}/{name}"] = value
            for step in sorted(by_step):
                rec.log_scalars(step, by_step[step])
        names = list(dict.fromkeys(k for r in runs for k in r.metrics))
        rows = ["| run | group | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
        for r in runs:
            cells = [_fmt(float(r.metrics[n])) if _is_number(r.metrics.get(n)) else str(r.metrics.get(n, "-"))
                     for n in names]
            rows.append(f"| {r.label} | {r.group} | " + " | ".join(cells) + " |")
        doc = (f"# {title or 'Runs side by side'}\n\nValues in nats where a unit applies; each group's reference "
               "view is shared by its runs.\n\n" + "\n".join(rows))
        rec.log_document("summary", doc)
    return rec


# -- reading back --------------------------------------------------------------------------------------

def _decode_component(name: str, batch: Any) -> Any:
    """One row's component batch (a pyarrow list scalar) as numpy / python values."""
    if not batch.is_valid:
        return None
    items = batch.values
    if name == "Image:buffer":  # list<list<uint8>>: keep it in arrow, images can be large
        return [np.asarray(b.values.to_numpy(zero_copy_only=False)) for b in items]
    if name == "LineStrips2D:strips":
        return [np.asarray(strip, dtype=np.float64).reshape(-1, 2) for strip in items.to_pylist()]
    if name == "Tensor:data":
        out = []
        for t in items.to_pylist():
            out.append(np.asarray(t["buffer"]).reshape([int(s) for s in t["shape"]]))
        return out[0] if len(out) == 1 else out
    py = items.to_pylist()
    if not py:
        return np.array([])
    if all(isinstance(v, str) for v in py) or any(isinstance(v, dict | bytes) for v in py):
        return py
    try:
        arr = np.asarray(py)
    except ValueError:  # ragged, e.g. several line strips of different lengths
        return [np.asarray(v) for v in py]
    return py if arr.dtype == object else arr


def _decode_image(row: dict[str, Any]) -> np.ndarray | None:
    buf, fmt = row.get("Image:buffer"), row.get("Image:format")
    if buf is None or fmt is None:
        return None
    f = fmt[0]
    channels = {1: 1, 2: 3, 3: 4, 4: 3, 5: 4}.get(f.get("color_model") or 0, 1)
    dtype = {6: np.uint8, 7: np.int8, 8: np.uint16, 9: np.int16, 10: np.uint32, 11: np.int32, 12: np.uint64,
             13: np.int64, 33: np.float16, 34: np.float32, 35: np.float64}.get(f.get("channel_datatype") or 6)
    raw = np.asarray(buf[0], dtype=np.uint8).tobytes()
    arr = np.frombuffer(raw, dtype=dtype).reshape(int(f["height"]), int(f["width"]), channels)
    return arr[:, :, 0] if channels == 1 else arr


def read_recording(path: str | os.PathLike[str]) -> dict[str, list[dict[str, Any]]]:
    """Read an ``.rrd`` file (also one cut short by a killed process) with :class:`rerun.chunk.RrdReader`.

    Returns entity path (as logged, no leading slash, Rerun-escaped) -> list of rows, static rows first,
    then in "step" order. Each row is a dict mapping component names (``"Scalars:scalars"``,
    ``"Tensor:data"``, ``"TextDocument:text"``, ``"Points2D:positions"`` ...) to the decoded batch (numpy
    arrays, or lists of python values for text), plus ``"static"`` (bool), ``"step"`` (int or None),
    ``"times"`` (timeline -> int; ``log_time`` in ns), for images ``"image"`` (HxW or HxWxC array) and for
    tensors ``"Tensor:names"`` (the dim names). Only the first recording store in the file is read.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():  # a file cut short by a kill has no footer; stream() reads it anyway
        warnings.filterwarnings("ignore", message=".*no footer.*")
        reader = RrdReader(pathlib.Path(path))
    keyed: dict[str, list[tuple[tuple[int, int, bytes], dict[str, Any]]]] = {}
    for chunk in reader.stream():
        rb = chunk.to_record_batch()
        entity = chunk.entity_path.lstrip("/")
        kinds = {f.name: (f.metadata or {}).get(b"rerun:kind", b"").decode() for f in rb.schema}
        index_cols = [n for n, k in kinds.items() if k == "index"]
        data_cols = [n for n, k in kinds.items() if k == "data"]
        row_ids = rb.column("rerun.controls.RowId").to_pylist() if "rerun.controls.RowId" in kinds else None
        times = {}
        for n in index_cols:
            col = rb.column(n)
            if pa.types.is_timestamp(col.type) or pa.types.is_duration(col.type):
                col = col.cast(pa.int64())
            times[n] = col.to_pylist()
        for i in range(rb.num_rows):
            row: dict[str, Any] = {}
            for n in data_cols:
                row[n] = _decode_component(n, rb.column(n)[i])
            if "Tensor:data" in data_cols and rb.column("Tensor:data")[i].is_valid:
                t = rb.column("Tensor:data")[i].values.to_pylist()
                row["Tensor:names"] = list(t[0].get("names") or []) if t else []
            image = _decode_image(row)
            if image is not None:
                row["image"] = image
            row_times = {n: times[n][i] for n in index_cols if times[n][i] is not None}
            row["times"] = row_times
            row["static"] = bool(chunk.is_static)
            row["step"] = row_times.get(TIMELINE)
            rid = row_ids[i] if row_ids is not None else b""
            order = (0 if row["static"] else 1, row["step"] if row["step"] is not None else -1, rid)
            keyed.setdefault(entity, []).append((order, row))
    return {e: [r for _, r in sorted(rows, key=lambda x: x[0])] for e, rows in keyed.items()}


# -- viewing -------------------------------------------------------------------------------------------

def _bundled_binary() -> pathlib.Path | None:
    try:
        import rerun_cli
    except ImportError:
        return None
    exe = pathlib.Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
    return exe if exe.is_file() and os.access(exe, os.X_OK) else None


def rerun_command(path: str | os.PathLike[str]) -> list[str]:
    """The command line that opens ``path`` in the Rerun viewer (the bundled ``rerun`` binary if present,
    else ``rerun`` on PATH, else ``python -m rerun``)."""
    exe = _bundled_binary()
    if exe is not None:
        return [str(exe), str(path)]
    which = shutil.which("rerun")
    if which:
        return [which, str(path)]
    return [sys.executable, "-m", "rerun", str(path)]


def serve_web_command(paths: Sequence[str | os.PathLike[str]], *, host: str, web_port: int,
                      grpc_port: int) -> list[str]:
    """The command line that serves ``paths`` in the Rerun web viewer bundled with the SDK.

    Both servers (the viewer's HTTP page on ``web_port``, the gRPC data server on ``grpc_port``; 0 picks a free
    port) bind to ``host`` only: ``rerun --serve-web`` alone would listen on every interface (0.0.0.0).
    """
    command = rerun_command(paths[0])[:-1]
    return [*command, "--serve-web", "--bind", str(host), "--web-viewer-port", str(int(web_port)),
            "--port", str(int(grpc_port)), *(str(p) for p in paths)]


def open_in_viewer(path: str | os.PathLike[str]) -> bool:
    """Spawn the Rerun viewer on ``path`` when a display is available (DISPLAY or WAYLAND_DISPLAY set).

    Returns True if the viewer was started, False otherwise (the caller then prints :func:`rerun_command`).
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        subprocess.Popen(rerun_command(path), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError:
        return False
    return True
