"""`empbench sweep` without running cells: grid syntax, TOML files, the manifest, the leaderboard header command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from empbench.base.errors import EmpbenchError, UnknownNameError
from empbench.running.cells import sweep_command
from empbench.running.records import run_records
from empbench.sweep.driver import SweepConfig, run_sweep
from empbench.sweep.engines import make_engine
from empbench.sweep.grid import (
    Cell,
    GridError,
    GridSpec,
    Resources,
    build_grid,
    format_seeds,
    load_grid_file,
    parse_estimator,
    parse_memory,
    parse_seeds,
)
from empbench.sweep.manifest import Manifest, ManifestError, cell_states, read_events

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("text, seeds", [("0-2", [0, 1, 2]), ("0,3,5", [0, 3, 5]), ("0-2+7", [0, 1, 2, 7]),
                                         ("4", [4]), (" 1 - 3 , 2", [1, 2, 3]), ([2, 0], [0, 2]), (3, [3])])
def test_seed_specs(text, seeds):
    assert parse_seeds(text) == seeds
    assert parse_seeds(format_seeds(seeds)) == seeds
    assert parse_seeds(format_seeds(seeds, sep="+")) == seeds


@pytest.mark.parametrize("text, match", [("2-0", "backwards"), ("a", "cannot read"), ("", "cannot read"),
                                         ("-1", "cannot read"), ([True], "whole numbers")])
def test_bad_seed_specs_name_the_fix(text, match):
    with pytest.raises(GridError, match=match):
        parse_seeds(text)


def test_estimator_specs_round_trip():
    spec = parse_estimator("latent:cpu@0-2+5")
    assert (spec.name, spec.preset, spec.seeds) == ("latent", "cpu", (0, 1, 2, 5))
    assert parse_estimator(str(spec)) == spec
    assert parse_estimator("analytic") == parse_estimator(" analytic ")
    for bad in ("latent:", "latent@", ":cpu", "lat ent"):
        with pytest.raises(GridError, match="NAME\\[:PRESET\\]\\[@SEEDS\\]"):
            parse_estimator(bad)


def test_grid_cells_resolve_default_presets_and_overrides(data_dir):
    grid = build_grid(estimators="analytic,latent-state:tiny@1-2", envs=f"pendulum,{data_dir / 'pendulum_9x9.xml'}",
                      seeds="0")
    cells = grid.cells()
    keys = [c.key for c in cells]
    assert keys == ["pendulum/analytic/default-seed0", "pendulum_9x9/analytic/default-seed0",
                    "pendulum/latent-state/tiny-seed1", "pendulum/latent-state/tiny-seed2",
                    "pendulum_9x9/latent-state/tiny-seed1", "pendulum_9x9/latent-state/tiny-seed2"]
    assert Path(cells[1].env).is_absolute()  # scene files travel as absolute paths
    assert GridSpec.from_dict(json.loads(json.dumps(grid.as_dict()))).cells() == cells  # the manifest's form
    # --preset applies to estimators without their own; their default otherwise
    assert [c.preset for c in build_grid(estimators="latent,latent-state", envs="pendulum").cells()] == \
        ["rollout", "cpu"]
    assert {c.preset for c in build_grid(estimators="latent,latent-state:cpu", envs="pendulum",
                                         preset="tiny").cells()} == {"tiny", "cpu"}


def test_grid_errors_name_the_thing_and_the_fix(tmp_path):
    with pytest.raises(GridError, match="names no estimator"):
        build_grid(estimators=None, envs="pendulum")
    with pytest.raises(GridError, match="names no env"):
        build_grid(estimators="analytic", envs="")
    with pytest.raises(UnknownNameError, match="Did you mean 'analytic'"):
        build_grid(estimators="analytc", envs="pendulum").cells()
    with pytest.raises(UnknownNameError, match="preset"):
        build_grid(estimators="latent:huge", envs="pendulum").cells()
    with pytest.raises(UnknownNameError, match="env"):
        build_grid(estimators="analytic", envs="pendulm").cells()
    with pytest.raises(GridError, match="does not exist"):
        build_grid(estimators="analytic", envs=str(tmp_path / "nope.xml")).cells()
    with pytest.raises(GridError, match="more than once"):
        build_grid(estimators="analytic,analytic:default", envs="pendulum").cells()
    with pytest.raises(GridError, match="--cpus"):
        Resources(cpus=0)
    assert parse_memory("4GB") == 4 * 1024**3 and parse_memory("512MiB") == 512 * 1024**2 and parse_memory(None) is None
    with pytest.raises(GridError, match="--memory"):
        parse_memory("lots")


def test_toml_grid_file(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text('envs = ["pendulum", "double_tunnel"]\nseeds = "0-1"\n'
                    'estimators = ["analytic", {name = "latent", preset = "tiny", seeds = [3]}]\n'
                    '[resources]\ncpus = 2\nmemory = "1GB"\n')
    data = load_grid_file(path)
    grid = build_grid(estimators=data["estimators"], envs=data["envs"], seeds=data["seeds"])
    assert [c.key for c in grid.cells()] == ["pendulum/analytic/default-seed0", "pendulum/analytic/default-seed1",
                                             "double_tunnel/analytic/default-seed0",
                                             "double_tunnel/analytic/default-seed1",
                                             "pendulum/latent/tiny-seed3", "double_tunnel/latent/tiny-seed3"]
    assert data["resources"] == {"cpus": 2, "memory": "1GB"}
    path.write_text('envs = ["pendulum"]\nestimator = ["analytic"]\n')
    with pytest.raises(GridError, match="unknown key.*estimator"):
        load_grid_file(path)
    path.write_text("envs = [")
    with pytest.raises(GridError, match="not valid TOML"):
        load_grid_file(path)


def test_bad_engine_and_missing_grid_are_clear_errors(tmp_path, monkeypatch):
    with pytest.raises(UnknownNameError, match="unknown engine 'rayy'. Did you mean 'ray'"):
        make_engine("rayy", tmp_path, workers=None, resources=Resources())
    with pytest.raises(EmpbenchError, match="--address is for --engine ray"):
        make_engine("local", tmp_path, workers=None, resources=Resources(), address="auto")
    with pytest.raises(EmpbenchError, match="nothing to resume"):
        run_sweep(SweepConfig(grid=None, out=tmp_path / "none", resume=True))
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(EmpbenchError, match=r"pip install 'empbench\[ray\]'"):
        make_engine("ray", tmp_path, workers=1, resources=Resources())
    assert not (tmp_path / "manifest.jsonl").exists()


def test_manifest_is_append_only_and_tolerates_a_torn_last_line(tmp_path):
    path = tmp_path / "manifest.jsonl"
    with Manifest.open(path) as m:
        m.append("scheduled", cell="a")
        m.append("running", cell="a")
        m.append("done", cell="a", run_dir="x")
        m.append("running", cell="b")
    whole = path.read_bytes()
    path.write_bytes(whole + b'{"event": "done", "cell": "b", "run_d')  # SIGKILL mid-write
    events = read_events(path)
    assert [e["event"] for e in events] == ["scheduled", "running", "done", "running"]
    states = cell_states(events)
    assert states["a"]["event"] == "done" and states["b"]["event"] == "running"
    with Manifest.open(path) as m:  # reopening cuts the torn tail off, says so, and appends on a fresh line
        m.append("done", cell="b")
    events = read_events(path)
    assert path.read_bytes().startswith(whole)
    assert [e["event"] for e in events][-2:] == ["repaired", "done"]
    assert events[-2]["dropped_bytes"] == len(b'{"event": "done", "cell": "b", "run_d')
    assert cell_states(events)["b"]["event"] == "done"
    path.write_bytes(whole[:10] + b"garbage\n" + whole)
    with pytest.raises(ManifestError, match="line 1"):
        read_events(path)


def _result_groups(results):
    groups = {}
    for r in results:
        groups.setdefault((r["estimator"], r["preset"]), set()).add(r["seed"])
    return groups


def test_sweep_command_reproduces_the_committed_grid():
    results = run_records(REPO / "leaderboards")
    if not results:
        pytest.skip("no committed results")
    by_env = {}
    for r in results:
        by_env.setdefault(r.env_slug, []).append(r)
    for slug, rs in by_env.items():
        cmd = sweep_command(rs[0].env, [(r.estimator, r.preset, r.seed) for r in rs])
        assert cmd in (REPO / "leaderboards" / f"{slug}.md").read_text()
        args = cmd.split()
        assert args[:2] == ["empbench", "sweep"]
        flags = dict(zip(args[2::2], args[3::2]))
        grid = build_grid(estimators=flags["--estimators"], envs=flags["--envs"], seeds=flags["--seeds"])
        cells = grid.cells()
        assert {(c.estimator, c.preset, c.seed) for c in cells} == {(r.estimator, r.preset, r.seed) for r in rs}
        assert len(cells) == len(rs)


def test_sweep_command_uses_the_common_seeds():
    rs = [("a", "p", s) for s in (0, 1, 2)] + [("b", "q", s) for s in (0, 1, 2)] + [("c", "r", 4)]
    assert sweep_command("pendulum", rs) == "empbench sweep --envs pendulum --estimators a:p,b:q,c:r@4 --seeds 0-2 " \
                                           "--leaderboard leaderboards"
    assert Cell("a", "pendulum", "p", 0).file_key == "pendulum--a--p-seed0"
