"""The example third-party plugin (plugins/empbench-reachable, installed by scripts/install.sh): a distribution of
its own, registered only through the `empbench` entry-point group, and its own test suite passes."""

from __future__ import annotations

import importlib.metadata as md
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PLUGIN = REPO / "plugins" / "empbench-reachable"


@pytest.fixture(scope="module")
def installed():
    try:
        return md.distribution("empbench-reachable")
    except md.PackageNotFoundError:
        pytest.fail("empbench-reachable is not installed; run scripts/install.sh (it installs "
                    "plugins/empbench-reachable)")


def test_registered_only_through_its_own_entry_point(installed):
    ours = [(ep.group, ep.name, ep.value) for ep in installed.entry_points]
    assert ours == [("empbench", "reachable", "empbench_reachable")]
    main = {ep.value for ep in md.distribution("empbench").entry_points if ep.group == "empbench"}
    assert "empbench_reachable" not in main
    from empbench.contract.registry import get_plugins

    record = get_plugins().records["reachable"]
    assert record.error is None and record.distribution == "empbench-reachable"


def test_its_own_tests_pass(installed, tmp_path, tmp_path_factory, data_dir):
    cache = tmp_path_factory.getbasetemp() / "shared-reference-cache"  # this session's, shared by the plugin tests
    env = {**os.environ, "EMPBENCH_CACHE": str(cache)}
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(PLUGIN),
                          f"--empbench-env={data_dir / 'pendulum_9x9.xml'}", "--empbench-states", "3",
                          f"--basetemp={tmp_path / 'tmp'}"],
                         capture_output=True, text=True, env=env, cwd=PLUGIN, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "5 passed" in out.stdout and "reachable" in out.stdout
