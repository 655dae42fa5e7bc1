"""The plugin system: entry points load one at a time, faults are isolated and reported by plugin name."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types

import numpy as np
import pytest

import empbench
from empbench.contract.registry import PluginSystem, get_plugins


class Constant:
    def __init__(self, scene, *, preset, seed, device):
        self.value = {"low": 0.5, "high": 2.0}[preset]

    def fit(self, context):
        pass

    def evaluate(self, batch):
        return np.full(len(batch), self.value)


def make_plugin(**hooks):
    mod = types.ModuleType("throwaway")
    for name, fn in hooks.items():
        setattr(mod, name, empbench.hookimpl(fn))
    return mod


def test_builtins_load_by_import_path_through_the_same_hooks():
    import importlib.metadata as md

    from empbench.contract.registry import DEFAULT_PLUGINS

    assert not [ep for ep in md.distribution("empbench").entry_points if ep.group == "empbench"]
    system = get_plugins()
    assert set(DEFAULT_PLUGINS) <= set(system.records)
    for name in ("scenes", "metrics", "reference", "analytic"):
        record = system.records[name]
        assert record.error is None and record.distribution == "empbench" and record.version
    assert {"reference", "analytic"} <= set(system.estimators)
    assert {"pendulum", "double_tunnel", "dmc:pendulum-swingup", "dmc:cartpole-balance"} <= set(system.envs)
    assert {"spearman", "pearson", "nrmse_affine", "argmax_error", "top10_iou"} <= set(system.metrics)


def test_register_and_unregister_a_throwaway_plugin():
    system = PluginSystem()

    def register_estimators(register):
        register("constant", Constant, observation="state", presets=("low", "high"))

    record = system.add_plugin(make_plugin(register_estimators=register_estimators), name="throwaway")
    assert record.error is None and record.provides == ("estimator:constant",)
    assert system.estimator("constant").presets == ("low", "high")
    system.remove_plugin("throwaway")
    assert "constant" not in system.estimators and "throwaway" not in system.records


def test_a_hook_that_raises_is_reported_and_rolled_back_while_others_load():
    system = PluginSystem()

    def bad(register):
        register("half", Constant)
        raise RuntimeError("boom inside the hook")

    def good(register):
        register("fine", Constant)

    system.add_plugin(make_plugin(register_estimators=bad), name="bad")
    system.add_plugin(make_plugin(register_estimators=good), name="good")
    assert "boom inside the hook" in system.records["bad"].error
    assert "half" not in system.estimators and "fine" in system.estimators


def test_a_hookimpl_with_a_wrong_signature_is_rejected_by_name():
    system = PluginSystem()

    def register_estimators(register, unexpected):
        pass

    record = system.add_plugin(make_plugin(register_estimators=register_estimators), name="wrongsig")
    assert record.error and "invalid hook implementation" in record.error and "unexpected" in record.error
    assert system.failures.keys() == {"wrongsig"}


def test_duplicate_names_and_bad_declarations_fail_only_that_plugin():
    system = PluginSystem()
    system.add_plugin(make_plugin(register_estimators=lambda register: register("dup", Constant)), name="first")
    second = system.add_plugin(make_plugin(register_estimators=lambda register: register("dup", Constant)),
                               name="second")
    assert "already registered by plugin 'first'" in second.error
    third = system.add_plugin(make_plugin(register_estimators=lambda register: register(
        "odd", Constant, observation="smell")), name="third")
    assert "observation must be one of" in third.error
    assert system.estimator("dup").plugin == "first"


def test_unknown_names_suggest_close_ones():
    with pytest.raises(KeyError) as err:
        get_plugins().estimator("analytik")
    assert "Did you mean 'analytic'" in str(err.value)


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "empbench.cli", *args], capture_output=True, text=True,
                          env=env, timeout=120)


def test_a_third_party_plugin_that_fails_to_import_is_listed_and_the_rest_load(tmp_path):
    # a real distribution on sys.path with an entry point in the empbench group whose module raises on import
    dist = tmp_path / "broken_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[empbench]\nbroken = broken_plugin_mod\n")
    (tmp_path / "broken_plugin_mod.py").write_text("raise ImportError('this plugin is broken on purpose')\n")
    import os

    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = _cli("plugins", "--json", env=env)
    assert out.returncode == 0, out.stderr
    records = {r["name"]: r for r in json.loads(out.stdout)}
    assert "broken on purpose" in records["broken"]["error"] and records["broken"]["distribution"] == "broken-plugin"
    assert records["analytic"]["error"] is None and records["reference"]["error"] is None
    # and the autoload switch keeps third-party plugins out entirely
    out = _cli("plugins", "--json", env={**env, "EMPBENCH_DISABLE_PLUGIN_AUTOLOAD": "1"})
    names = {r["name"] for r in json.loads(out.stdout)}
    assert "broken" not in names and {"analytic", "reference", "scenes"} <= names


def test_cli_lists_envs_estimators_and_suggests_names():
    out = _cli("envs")
    assert "pendulum" in out.stdout and "double_tunnel" in out.stdout and "dmc:cartpole-balance" in out.stdout
    out = _cli("estimators")
    assert "analytic" in out.stdout and "reference" in out.stdout
    out = _cli("run", "refrence", "pendulum")
    assert out.returncode == 2 and "Did you mean 'reference'" in out.stderr and "Traceback" not in out.stderr
    out = _cli("run", "analytic", "pendullum")
    assert out.returncode == 2 and "Did you mean 'pendulum'" in out.stderr
    out = _cli("--help")
    assert out.returncode == 0 and "empbench run analytic pendulum" in out.stdout


def test_a_source_tree_works_without_being_installed(tmp_path):
    """A copy of the source tree, on a path without site processing (so no editable install): the built-ins load by
    import path from its plugins/ folder and the built-in scenes from its envs_xml/."""
    import ast
    import shutil
    import site
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    for folder in ("empbench", "plugins", "envs_xml"):
        shutil.copytree(root / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    deps = site.getsitepackages()
    for pth in (p for d in list(deps) for p in Path(d).glob("*.pth")):  # venvs chained by a plain-path .pth line
        deps += [line for line in pth.read_text().splitlines() if line.startswith("/")]
    code = ("import empbench; from empbench.contract.registry import get_plugins; "
            "from empbench.sim.scenes import load_scene; s = get_plugins(); print(empbench.__file__); "
            "print(sorted(s.estimators)); "
            "print(load_scene('pendulum').name)")
    out = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True, timeout=600, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *deps]),
                              "EMPBENCH_DISABLE_PLUGIN_AUTOLOAD": "1"})
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == str(tmp_path / "empbench" / "__init__.py")
    assert {"reference", "analytic", "latent", "variational"} <= set(ast.literal_eval(lines[1]))
    assert lines[2] == "pendulum"


def test_the_documented_encoder_plugin_works_and_a_second_estimator_reuses_its_fit(tmp_path, data_dir, monkeypatch):
    """docs/plugins.md's encoder plugin, exactly as written, registered as a plugin: a pixel estimator runs on its codes
    (``--encoder randproj:d_z=8``), and a second estimator on the same scene and seed loads the fitted encoder from
    the cache instead of fitting it again (its run's cost block says so)."""
    import re
    from pathlib import Path

    from empbench.running.runner import RunConfig, run

    text = (Path(__file__).resolve().parents[1] / "docs" / "plugins.md").read_text()
    (code,) = [block for block in re.findall(r"```python\n(.*?)```", text, re.S) if "register_encoders" in block]
    assert len(code.strip().splitlines()) <= 35
    module = types.ModuleType("empbench_randproj")
    exec(compile(code, "docs/plugins.md", "exec"), module.__dict__)
    system = get_plugins()
    system.add_plugin(module, name="randproj")
    try:
        assert system.encoder("randproj").observation == "pixels"
        env = str(data_dir / "pendulum_9x9.xml")
        first = run(RunConfig("contrastive", env, preset="tiny", encoder="randproj:d_z=8", out=tmp_path,
                              progress=False))
        second = run(RunConfig("variational", env, preset="tiny", encoder="randproj:d_z=8", out=tmp_path,
                               progress=False))
        (used_first,), (used_second,) = first.metrics["cost"]["encoders"], second.metrics["cost"]["encoders"]
        assert used_first["source"] == "fit" and used_second["source"] == "cache"
        assert used_first["key"] == used_second["key"] and used_second["settings"] == {"d_z": 8, "pool": 8}
        assert first.metrics["encoder"] == second.metrics["encoder"] == "randproj"
        assert np.all(np.isfinite(first.estimate[first.grid.mask.ravel()]))
    finally:
        system.remove_plugin("randproj")
