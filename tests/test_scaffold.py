"""`empbench new-plugin`: the guide's path end to end on a fresh scaffold (install, list, run, then check and score
with pytest), and the scaffold's refusals. The scaffold is installed with `pip --target` into tmp_path and found
through PYTHONPATH, so the shared environment is left untouched."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from empbench.base.errors import EmpbenchError
from empbench.testing.scaffold import PluginNames, render_template, scaffold_plugin

BIN = Path(sys.executable).parent


def _run(args, *, env, cwd=None, timeout=300):
    out = subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)
    assert out.returncode == 0, f"{' '.join(map(str, args))} failed ({out.returncode}):\n{out.stdout}\n{out.stderr}"
    return out.stdout


def test_a_scaffolded_plugin_installs_lists_checks_runs_and_scores(tmp_path, tmp_path_factory, data_dir):
    scene = str(data_dir / "pendulum_9x9.xml")
    cache = tmp_path_factory.getbasetemp() / "shared-reference-cache"  # this session's, shared by the plugin tests
    env = {**os.environ, "EMPBENCH_CACHE": str(cache), "PYTHONPATH": str(tmp_path / "site")}
    # 1. scaffold (through the CLI, as the guide says)
    out = _run([BIN / "empbench", "new-plugin", "spread-test", "--dir", tmp_path], env=env)
    folder = tmp_path / "empbench-spread-test"
    assert "wrote" in out and (folder / "pyproject.toml").exists()
    # 2. install: one pip command
    _run([sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps",
          "--no-build-isolation", "--target", tmp_path / "site", folder], env=env)
    # 3. listed by `empbench plugins`, from its own distribution
    records = {r["name"]: r for r in json.loads(_run([BIN / "empbench", "plugins", "--json"], env=env))}
    record = records["spread-test"]
    assert record["error"] is None and record["distribution"] == "empbench-spread-test"
    assert record["provides"] == ["estimator:spread-test"]
    # 4. `empbench run NAME ENV` scores it against the reference
    out = _run([BIN / "empbench", "run", "spread-test", scene, "--out", tmp_path / "runs", "--no-progress"], env=env)
    metrics = json.loads(next((tmp_path / "runs").glob("*/metrics.json")).read_text())
    assert metrics["plugin"] == "spread-test" and metrics["metrics"]["spearman"] > 0.7 and "spearman" in out
    # 5. its own tests pass under pytest: check_estimator (through the empbench_check fixture) keeps all 13 rules,
    # the score fixture's Spearman clears the template's floor, and the summary table says so
    out = _run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--empbench-env={scene}",
                "--empbench-states", "3", f"--basetemp={tmp_path / 'pytest'}"], env=env, cwd=folder)
    assert "3 passed" in out and "empbench: conformance and scores" in out
    row = next(line for line in out.splitlines() if line.startswith("spread-test "))
    assert "13/13 ok" in row and float(row.split()[6]) > 0.7  # conformance "13/13 ok", then the Spearman column


def test_names_are_validated_and_derived():
    names = PluginNames.from_name("my-est")
    assert (names.estimator, names.dist, names.package, names.class_name) == (
        "my-est", "empbench-my-est", "empbench_my_est", "MyEst")
    assert PluginNames.from_name("empbench-gp").estimator == "gp"
    for bad in ("My Est", "1abc", "a--b", "x" * 41, ""):
        with pytest.raises(EmpbenchError, match="not usable"):
            PluginNames.from_name(bad)


def test_every_placeholder_is_filled_and_the_code_compiles():
    files = render_template(PluginNames.from_name("abc"))
    assert set(map(str, files)) == {"pyproject.toml", "README.md", "src/empbench_abc/__init__.py",
                                    "tests/test_empbench_abc.py"}
    for path, text in files.items():
        assert "{{" not in text
        if path.suffix == ".py":
            compile(text, str(path), "exec")
    assert 'abc = "empbench_abc"' in files[Path("pyproject.toml")]


def test_refusals_write_nothing(tmp_path):
    scaffold_plugin("twice", tmp_path, check_installed=False)
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(EmpbenchError, match="already exists"):
        scaffold_plugin("twice", tmp_path, check_installed=False)
    with pytest.raises(EmpbenchError, match="already registered by plugin 'analytic'"):
        scaffold_plugin("analytic", tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == before == ["empbench-twice"]
    out = subprocess.run([BIN / "empbench", "new-plugin", "Bad Name", "--dir", tmp_path], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and "not usable" in out.stderr and "Traceback" not in out.stderr
