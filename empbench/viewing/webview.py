"""Looking at runs where there is no display: the Rerun web viewer bundled with rerun-sdk, served on loopback.

``empbench view RUN [RUN ...] --web`` runs :class:`WebViewer`: the SDK's ``rerun --serve-web`` with both of its
servers (the viewer page over HTTP, the recordings over gRPC) bound to one address, 127.0.0.1 unless told
otherwise (rerun alone binds 0.0.0.0, every interface). It prints the address to open and the ``ssh -L`` line that
forwards both ports from a laptop, and stops the server on Ctrl-C or SIGTERM, leaving no process behind (the server
runs in its own process group, is terminated with it, and on Linux also dies with its parent).

One run is served as its own ``run.rrd``. Several runs (or a sweep folder, whose cells are runs) are first written
into one comparison recording (:func:`empbench.viewing.recording.write_comparison`): runs of one env share its reference
view, and each run (each sweep cell) gets its own estimate and error view, its curves in one shared plot and a row
in one summary table. See docs/viewing.md.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import numpy as np

from empbench.base.errors import EmpbenchError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 9090
STARTUP_SECONDS = 60.0
STOP_SECONDS = 5.0
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_WEB = re.compile(r"Hosting a web-viewer at https?://\S+?:(\d+)")
_GRPC = re.compile(r"Listening for gRPC connections on \S+?:(\d+)")
_WILDCARD = {"0.0.0.0", "::", ""}


# --------------------------------------------------------------------------------------------- the runs
@dataclass(frozen=True)
class RunFolder:
    """A finished run folder (``metrics.json``, ``run.rrd`` and, for ``empbench run``, ``landscape.npz``)."""

    path: Path

    @property
    def recording(self) -> Path:
        return self.path / "run.rrd"

    def metrics(self) -> dict:
        try:
            return json.loads((self.path / "metrics.json").read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise EmpbenchError(f"run folder {str(self.path)!r} has no readable metrics.json ({exc}); "
                                "pass folders written by `empbench run`") from exc


def find_runs(args: list[Path] | tuple[Path, ...]) -> list[Path]:
    """The recordings named by ``args``: ``.rrd`` files, run folders, or folders holding run folders (a sweep).

    Folders of unfinished runs (``.<id>.partial``) are skipped. Raises naming the argument that holds none."""
    found: list[Path] = []
    for arg in args:
        arg = Path(arg)
        if arg.is_file() and arg.suffix == ".rrd":
            found.append(arg)
        elif (arg / "run.rrd").is_file():
            found.append(arg / "run.rrd")
        elif arg.is_dir():
            inner = sorted(p for p in arg.glob("**/run.rrd")
                           if not any(part.endswith(".partial") for part in p.relative_to(arg).parts))
            if not inner:
                raise EmpbenchError(f"no recording under {str(arg)!r}; pass a run folder written by `empbench run` "
                                    "(it holds run.rrd), a sweep's output folder, or an .rrd file")
            found.extend(inner)
        else:
            raise EmpbenchError(f"no recording at {str(arg)!r}; pass a run folder written by `empbench run`, "
                                "a sweep's output folder, or an .rrd file")
    return list(dict.fromkeys(p.resolve() for p in found))


def _curves(recording: Path) -> dict[str, list[tuple[int, float]]]:
    from empbench.viewing.recording import read_recording

    curves: dict[str, list[tuple[int, float]]] = {}
    for entity, rows in read_recording(recording).items():
        if not entity.startswith("train/"):
            continue
        points = [(int(r["step"]), float(r["Scalars:scalars"][0])) for r in rows
                  if r.get("step") is not None and r.get("Scalars:scalars") is not None]
        if points:
            curves[entity[len("train/"):]] = points
    return curves


def compared_run(folder: Path, label: str):  # -> empbench.viewing.recording.ComparedRun
    """One ``empbench run`` folder as a run of a comparison (its landscapes, headline metrics and curves)."""
    from empbench.viewing.recording import ComparedRun

    run = RunFolder(folder)
    npz_path = folder / "landscape.npz"
    if not npz_path.is_file():
        raise EmpbenchError(f"run folder {str(folder)!r} has no landscape.npz, so it cannot be shown beside other "
                            "runs; view it alone with `empbench view RUN --web`")
    metrics = run.metrics()
    with np.load(npz_path) as npz:
        n_axes = sum(1 for k in npz.files if k.startswith("axis_"))
        axes = [np.asarray(npz[f"axis_{i}"]) for i in range(n_axes)]
        names = [str(x) for x in npz["axes_names"]]
        varying = [i for i, a in enumerate(axes) if len(a) > 1]
        if len(varying) != 2:
            raise EmpbenchError(f"run folder {str(folder)!r}: its grid varies in {len(varying)} components; the "
                                "side-by-side view draws two-dimensional landscapes only")
        shape2 = (len(axes[varying[0]]), len(axes[varying[1]]))
        lands = {"estimate": npz["estimate"].reshape(shape2), "reference": npz["reference"].reshape(shape2),
                 "error": npz["error_affine"].reshape(shape2)}
        mask = npz["scored"].reshape(shape2)
    numbers = {k: v for k, v in metrics.get("metrics", {}).items() if isinstance(v, int | float)}
    if "fit_seconds" in metrics.get("cost", {}):
        numbers["fit_seconds"] = metrics["cost"]["fit_seconds"]
    return ComparedRun(label=label, group=str(metrics.get("env_slug", metrics.get("env", "?"))),
                       axes=(axes[varying[0]], axes[varying[1]]), labels=(names[varying[0]], names[varying[1]]),
                       landscapes=lands, mask=mask, metrics=numbers, curves=_curves(run.recording))


def comparison_recording(recordings: list[Path], out: Path) -> Path:
    """Write ``out/comparison.rrd`` showing the runs of ``recordings`` side by side; returns its path."""
    from empbench.viewing.recording import write_comparison

    runs, seen = [], set()
    for rec in recordings:
        folder = rec.parent
        m = RunFolder(folder).metrics()
        label = "-".join(str(m[k]) for k in ("estimator", "preset") if k in m) + f"-seed{m.get('seed', '?')}"
        if label in seen or not label.strip("-"):
            label = m.get("run_id", folder.name)
        seen.add(label)
        runs.append(compared_run(folder, label))
    envs = sorted({r.group for r in runs})
    path = out / "comparison.rrd"
    write_comparison(path, runs, title=f"{len(runs)} runs on {', '.join(envs)}")
    return path


# ----------------------------------------------------------------------------------------- the server
def _die_with_parent() -> None:  # runs in the child between fork and exec (Linux: PR_SET_PDEATHSIG)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def display_host(host: str) -> str:
    """The host name to put in the printed address: the bound one, or this machine's name for a wildcard bind."""
    return socket.gethostname() if host in _WILDCARD else host


def viewer_url(host: str, web_port: int, grpc_port: int) -> str:
    """The address that opens the web viewer connected to its gRPC data server."""
    shown = display_host(host)
    shown = f"[{shown}]" if ":" in shown else shown
    data = f"rerun+http://{shown}:{grpc_port}/proxy"
    return f"http://{shown}:{web_port}/?url={quote(data, safe='')}"


def ssh_forward_line(web_port: int, grpc_port: int, host: str = DEFAULT_HOST) -> str:
    """The ``ssh -L`` command a laptop runs to reach a viewer served on this machine's ``host``."""
    target = "127.0.0.1" if host in _WILDCARD else host
    user = os.environ.get("USER") or "USER"
    return (f"ssh -N -L {web_port}:{target}:{web_port} -L {grpc_port}:{target}:{grpc_port} "
            f"{user}@{socket.gethostname()}")


class WebViewer:
    """``rerun --serve-web`` on ``recordings``, bound to ``host``; ``port`` 0 (or ``grpc_port`` 0) picks a free one.

    :meth:`start` returns once both servers listen (their real ports in :attr:`web_port`, :attr:`grpc_port`) or
    raises :class:`EmpbenchError` with rerun's own words; :meth:`stop` terminates the server's process group.
    """

    def __init__(self, recordings: list[Path], *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 grpc_port: int = 0) -> None:
        from empbench.viewing.recording import serve_web_command

        self._asked = {"--port": int(port), "--grpc-port": int(grpc_port)}  # the options' ports (0: a free one)
        for p in self._asked.values():
            if not 0 <= p <= 65535:
                raise EmpbenchError(f"port {p} is out of range; pass --port between 0 (a free port) and 65535")
        self.command = serve_web_command(recordings, host=host, web_port=port, grpc_port=grpc_port)
        self.host = host
        self.web_port: int | None = None
        self.grpc_port: int | None = None
        self._output: deque[str] = deque(maxlen=40)
        self._ready = threading.Event()
        self._proc: subprocess.Popen[str] | None = None

    @property
    def url(self) -> str:
        return viewer_url(self.host, self.web_port or 0, self.grpc_port or 0)

    @property
    def output(self) -> list[str]:
        """What the server printed lately (ANSI colours removed)."""
        return list(self._output)

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def _read(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for raw in self._proc.stdout:
            line = _ANSI.sub("", raw.rstrip())
            self._output.append(line)
            if (m := _WEB.search(line)) and self.web_port is None:
                self.web_port = int(m.group(1))
            if (m := _GRPC.search(line)) and self.grpc_port is None:
                self.grpc_port = int(m.group(1))
            if self.web_port is not None and self.grpc_port is not None:
                self._ready.set()

    def _check_ports_free(self) -> None:
        """Refuse a port another server listens on before starting rerun: rerun does not always report it (it has
        kept its data server running without the web one until the start timed out). The probe binds as a server
        does (SO_REUSEADDR: a port in TIME_WAIT is free), so it fails only where a socket already listens."""
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        for option, port in self._asked.items():
            if port == 0:
                continue
            with socket.socket(family, socket.SOCK_STREAM) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    probe.bind((self.host, port))
                except OSError as exc:
                    raise EmpbenchError(f"the Rerun web viewer cannot use {option} {port} on {self.host}: "
                                        f"{exc.strerror or exc}. Pass {option} 0 for a free port, or another "
                                        "port.") from exc

    def start(self, timeout: float = STARTUP_SECONDS) -> WebViewer:
        self._check_ports_free()
        try:
            self._proc = subprocess.Popen(
                self.command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True, preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        except OSError as exc:
            raise EmpbenchError(f"could not start the Rerun web viewer ({exc}); is rerun-sdk installed? "
                                f"command: {' '.join(self.command)}") from exc
        reader = threading.Thread(target=self._read, name="rerun-web-output", daemon=True)
        reader.start()
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.1):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                # the process may exit before its last lines (the reason) are read: read to the end of its output
                reader.join(STOP_SECONDS)
                said = "\n  ".join(self._output) or "(nothing)"
                hint = (" (a port is taken: pass --port 0 for a free one)" if "in use" in said.lower() else "")
                raise EmpbenchError(f"the Rerun web viewer did not start{hint}; it said:\n  {said}")
        return self

    def poll(self) -> int | None:
        return self._proc.poll() if self._proc is not None else None

    def stop(self) -> None:
        """Terminate the server's process group (SIGTERM, then SIGKILL after a few seconds) and reap it."""
        proc = self._proc
        if proc is None or proc.returncode is not None:
            return
        for sig, wait in ((signal.SIGTERM, STOP_SECONDS), (signal.SIGKILL, STOP_SECONDS)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                proc.wait(wait)
                break
            except subprocess.TimeoutExpired:
                continue

    def __enter__(self) -> WebViewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve_until_stopped(viewer: WebViewer, echo: Callable[[str], None]) -> None:
    """Start ``viewer``, print where to open it, and keep it up until Ctrl-C / SIGTERM (or until it exits)."""
    stop = threading.Event()
    handlers = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        viewer.start()
        assert viewer.web_port is not None and viewer.grpc_port is not None
        echo(f"Rerun web viewer (bundled with rerun-sdk) on {viewer.host}, page port {viewer.web_port}, "
             f"data port {viewer.grpc_port}")
        echo(f"  open: {viewer.url}")
        if viewer.host in _WILDCARD:
            echo("  warning: bound to every interface; anyone who can reach this machine can open it")
        else:
            echo("  from another machine, forward both ports first, then open the same address there:")
            echo(f"    {ssh_forward_line(viewer.web_port, viewer.grpc_port, viewer.host)}")
        echo("  Ctrl-C (or SIGTERM) stops it.")
        while not stop.wait(0.2):
            if viewer.poll() is not None:
                raise EmpbenchError(f"the Rerun web viewer exited (status {viewer.poll()}); it said:\n  "
                                    + "\n  ".join(viewer.output))
    finally:
        viewer.stop()
        for sig, old in handlers.items():
            signal.signal(sig, old)
    echo("stopped")


def view(args: tuple[Path, ...], *, web: bool, host: str, port: int, grpc_port: int,
         echo: Callable[[str], None]) -> None:
    """What ``empbench view`` does: one recording as it is, several side by side; natively or in the browser."""
    from empbench.viewing.recording import open_in_viewer, rerun_command

    if not args:
        raise EmpbenchError("pass at least one run folder (written by `empbench run`), sweep folder or .rrd file")
    recordings = find_runs(args)
    workdir = Path(tempfile.mkdtemp(prefix="empbench-view-")) if len(recordings) > 1 else None
    try:
        path = recordings[0] if workdir is None else comparison_recording(recordings, workdir)
        if len(recordings) > 1:
            echo(f"{len(recordings)} runs side by side in {path}")
        if web:
            serve_until_stopped(WebViewer([path], host=host, port=port, grpc_port=grpc_port), echo)
        elif not open_in_viewer(path):
            workdir = None  # the command printed below needs the file: leave it in the temporary folder
            echo("no display available; serve it to a browser with `empbench view ... --web`, or open it with:")
            echo("  " + " ".join(rerun_command(path)))
        else:
            workdir = None  # the native viewer reads the file after we return
    finally:
        if workdir is not None:
            shutil.rmtree(workdir, ignore_errors=True)
