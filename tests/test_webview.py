"""`empbench view RUN --web`: the bundled Rerun web viewer served on loopback, drawn by headless Chromium.

A real tiny run, the real `empbench` command in a subprocess, real HTTP, and Debian's `chromium` driven over the
DevTools protocol (its canvas drawn with SwiftShader, software WebGL). Chromium missing: those checks skip.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from empbench.running.runner import RunConfig, run

EMPBENCH = [sys.executable, "-c", "from empbench.cli import main; main()"]
#: The flags that make headless Chromium draw WebGL with no GPU (see docs/viewing.md).
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--no-first-run", "--disable-extensions", "--window-size=1280,800"]


def _chromium() -> str | None:
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)


def _non_loopback_ipv4() -> str | None:
    """An IPv4 address of this machine other than 127.x (the outbound interface's, else any from `ip`)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: only picks the route, sends nothing
            addr = s.getsockname()[0]
            if not addr.startswith("127."):
                return addr
    except OSError:
        pass
    try:
        out = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    return next((a for a in re.findall(r"inet (\d+\.\d+\.\d+\.\d+)", out) if not a.startswith("127.")), None)


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


class Served:
    """`empbench view RUN --web --port 0` in a subprocess, with what it printed."""

    def __init__(self, run_dir: Path) -> None:
        self.proc = subprocess.Popen([*EMPBENCH, "view", str(run_dir), "--web", "--port", "0"], text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.lines: list[str] = []
        deadline = time.monotonic() + 90
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line.rstrip())
            if "Ctrl-C" in line:
                break
        text = "\n".join(self.lines)
        m = re.search(r"open: (http://127\.0\.0\.1:(\d+)/\S+)", text)
        assert m, f"no address printed:\n{text}"
        self.url, self.port = m.group(1), int(m.group(2))
        self.grpc_port = int(re.search(r"data port (\d+)", text).group(1))
        self.server_pids = _children(self.proc.pid)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(30)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, data_dir) -> Path:
    result = run(RunConfig("latent-state", str(data_dir / "pendulum_9x9.xml"), seed=0, preset="tiny",
                           out=tmp_path_factory.mktemp("runs"), progress=False))
    return result.run_dir


@pytest.fixture(scope="module")
def served(tiny_run):
    server = Served(tiny_run)
    yield server
    server.stop()


def test_answers_on_loopback_and_prints_the_ssh_line(served):
    with urllib.request.urlopen(f"http://127.0.0.1:{served.port}/", timeout=10) as page:
        assert page.status == 200 and "Rerun" in page.read().decode()
    text = "\n".join(served.lines)
    assert f"-L {served.port}:127.0.0.1:{served.port}" in text and f"-L {served.grpc_port}:127.0.0.1:" in text
    assert f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{served.grpc_port}%2Fproxy" in served.url


def test_not_reachable_from_another_interface(served):
    addr = _non_loopback_ipv4()
    if addr is None:
        pytest.skip("this machine has no non-loopback IPv4 address to try")
    for port in (served.port, served.grpc_port):
        with pytest.raises(OSError):  # refused: nothing listens there
            socket.create_connection((addr, port), timeout=5).close()


class DevTools:
    """The few DevTools-protocol calls the test needs, over the page's websocket."""

    def __init__(self, ws) -> None:  # noqa: ANN001 - a websockets.sync connection
        self._ws = ws
        self._id = 0

    def call(self, method: str, **params):
        self._id += 1
        self._ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            message = json.loads(self._ws.recv(timeout=60))
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]


def _viridis_pixels(rgb: np.ndarray) -> tuple[int, int]:
    """(pixels within 14 of a viridis colour from its green-to-yellow half, distinct viridis levels among them):
    the landscape images; the viewer's own chrome is grey and blue."""
    import matplotlib

    levels = matplotlib.colormaps["viridis"](np.linspace(0.35, 1.0, 24))[:, :3] * 255
    px = rgb[::4, ::4].reshape(-1, 3).astype(np.float32)  # cells are tens of pixels wide: every 4th will do
    d = np.linalg.norm(px[:, None, :] - levels[None, :, :], axis=2)
    near = d.min(axis=1) < 14
    return int(near.sum()), len(np.unique(d.argmin(axis=1)[near]))


def test_the_pixel_check_sees_a_blank_viewer_as_blank():
    loading = np.full((600, 1000, 3), (13, 16, 17), dtype=np.uint8)  # the viewer's background while it loads
    loading[280:300, 400:600] = 255  # its "Loading..." text
    assert not _drawn(_viridis_pixels(loading))
    import matplotlib

    ramp = (matplotlib.colormaps["viridis"](np.linspace(0, 1, 400))[:, :3] * 255).astype(np.uint8)
    assert _drawn(_viridis_pixels(np.broadcast_to(ramp[None, :, :], (200, 400, 3))))


def test_headless_chromium_draws_the_landscapes(served, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("chromium is not installed (scripts/install.sh installs Debian's package as root)")
    from websockets.sync.client import connect

    profile = tempfile.mkdtemp(prefix="chromium-", dir=tmp_path)
    browser = subprocess.Popen([exe, *CHROMIUM_FLAGS, "--remote-debugging-port=0", f"--user-data-dir={profile}",
                                "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        ws_url = None
        assert browser.stderr is not None
        for line in browser.stderr:
            if "DevTools listening on" in line:
                ws_url = line.split(" on ", 1)[1].strip()
                break
        assert ws_url, "chromium printed no DevTools address"
        port = ws_url.split(":")[2].split("/")[0]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=10) as r:
            page = next(t for t in json.load(r) if t["type"] == "page")
        with connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=20) as ws:
            best, shot = _draw(DevTools(ws), served.url, tmp_path / "viewer.png")
        if os.environ.get("EMPBENCH_KEEP_SCREENSHOT"):
            shutil.copy(shot, os.environ["EMPBENCH_KEEP_SCREENSHOT"])
        assert _drawn(best), f"viewer canvas shows no landscape ({best}); last screenshot {shot}"
    finally:
        os.killpg(browser.pid, signal.SIGTERM)
        browser.wait(20)


def _drawn(best: tuple[int, int]) -> bool:
    return best[0] > 300 and best[1] >= 8


def _draw(tools: DevTools, url: str, shot: Path) -> tuple[tuple[int, int], Path]:
    """Open ``url`` and screenshot it each second until the canvas shows the landscapes (or 90 s pass)."""
    from PIL import Image

    tools.call("Page.navigate", url=url)
    deadline, best = time.monotonic() + 90, (0, 0)  # ~5-20 s on 2 free cores; far more on a loaded machine
    while time.monotonic() < deadline and not _drawn(best):
        time.sleep(1.0)
        rect = tools.call("Runtime.evaluate", returnByValue=True, expression=(
            "(() => { const c = document.querySelector('canvas'); if (!c) return null; "
            "const r = c.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()"))["result"]
        box = rect.get("value")
        if not box or box[2] < 200:
            continue
        png = base64.b64decode(tools.call("Page.captureScreenshot", format="png")["data"])
        shot.write_bytes(png)
        rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
        x, y, w, h = (int(round(v)) for v in box)
        best = max(best, _viridis_pixels(rgb[y:y + h, x:x + w]))
    return best, shot


def test_sigterm_leaves_no_process(tiny_run):
    server = Served(tiny_run)
    assert server.server_pids, "the rerun server process was not found"
    assert all(_alive(p) for p in server.server_pids)
    assert server.stop() == 0
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in server.server_pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in server.server_pids), "the rerun server outlived SIGTERM"
    with pytest.raises(OSError):
        urllib.request.urlopen(f"http://127.0.0.1:{server.port}/", timeout=3)


def test_several_runs_open_side_by_side_sharing_the_reference(tiny_run, tmp_path, data_dir):
    from rerun.chunk import RrdReader

    from empbench.viewing.recording import read_recording
    from empbench.viewing.webview import comparison_recording, find_runs

    other = run(RunConfig("analytic", str(data_dir / "pendulum_9x9.xml"), seed=0, out=tmp_path / "more",
                          progress=False)).run_dir
    (tmp_path / "more" / ".unfinished.partial").mkdir()
    (tmp_path / "more" / ".unfinished.partial" / "run.rrd").write_bytes(b"")
    recordings = find_runs([tiny_run, tmp_path / "more"])  # a run folder, and a folder of runs (a sweep's)
    assert recordings == [tiny_run.resolve() / "run.rrd", other.resolve() / "run.rrd"]
    path = comparison_recording(recordings, tmp_path / "cmp")
    data = read_recording(path)
    images = sorted(e for e in data if e.endswith("/image"))
    assert images == ["landscape/analytic-default-seed0/error/image", "landscape/analytic-default-seed0/estimate/image",
                      "landscape/latent-state-tiny-seed0/error/image",
                      "landscape/latent-state-tiny-seed0/estimate/image", "landscape/pendulum_9x9/reference/image"]
    assert any(e.startswith("train/latent-state-tiny-seed0/") for e in data)  # the curves came along
    summary = data["summary"][0]["TextDocument:text"][0]
    assert "| latent-state-tiny-seed0 | pendulum_9x9 |" in summary and "| analytic-default-seed0 |" in summary
    [store] = RrdReader(path).recordings()
    assert store.application_id == "empbench-comparison" and len(RrdReader(path).blueprints()) == 1


def test_bad_view_arguments_are_named(tmp_path, tiny_run):
    from click.testing import CliRunner

    from empbench.cli import main

    missing = CliRunner().invoke(main, ["view", str(tmp_path / "nowhere"), "--web"])
    assert missing.exit_code == 2 and "no recording at" in missing.output and "nowhere" in missing.output
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no recording under" in CliRunner().invoke(main, ["view", str(empty), "--web"]).output
    port = CliRunner().invoke(main, ["view", str(tiny_run), "--web", "--port", "70000"])
    assert port.exit_code == 2 and "--port" in port.output and "70000" in port.output


@pytest.mark.parametrize("option", ["--port", "--grpc-port"])
def test_a_taken_port_is_reported_with_the_fix(tiny_run, option):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run([*EMPBENCH, "view", str(tiny_run), "--web", option, str(port)], capture_output=True,
                             text=True, timeout=120)
    assert out.returncode == 2 and f"{option} 0" in out.stderr and "Address already in use" in out.stderr
    assert str(port) in out.stderr
