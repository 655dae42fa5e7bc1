"""Bad input: one clear message naming the file or value and the fix, exit status 2, and no result written.

Every case goes through the real command line (click's runner, in process) against a fresh output folder; after
each, the folder holds no run folder, no staging folder and no leaderboard file.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from empbench.cli import main

PENDULUM_9 = Path(__file__).parent / "data" / "pendulum_9x9.xml"


def _variant(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _scene_cases(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    good = PENDULUM_9.read_text()
    no_actuator = good[: good.index("<actuator>")] + good[good.index("</actuator>") + len("</actuator>"):]
    no_block = good[: good.index("<custom>")] + good[good.index("</custom>") + len("</custom>"):]
    zero_noise = good.replace('name="empbench:noise_std" data="', 'name="empbench:noise_std" data="0 ', 1)
    loop_a = _variant(tmp_path, "loop_a.xml", '<mujoco><include file="loop_b.xml"/></mujoco>')
    _variant(tmp_path, "loop_b.xml", '<mujoco><include file="loop_a.xml"/></mujoco>')
    binary = tmp_path / "binary.xml"
    binary.write_bytes(b"\x00\xff\xfe\x00 not text")
    return {
        "not XML": ([_variant(tmp_path, "notxml.xml", "this is not xml at all")], "not a valid MuJoCo MJCF"),
        "empty file": ([_variant(tmp_path, "empty.xml", "   \n")], "is empty"),
        "unknown attribute": ([_variant(tmp_path, "unknown_attr.xml", good.replace("<geom ", '<geom bogus="1" ', 1))],
                              "unrecognized attribute"),
        "missing actuator": ([_variant(tmp_path, "no_actuator.xml", no_actuator)], "no actuator"),
        "missing channel block": ([_variant(tmp_path, "no_block.xml", no_block)], "missing"),
        "inconsistent channel block": ([_variant(tmp_path, "zero_noise.xml", zero_noise)], "empbench:noise_std"),
        "include loop": ([loop_a], "already included"),
        "binary file": ([str(binary)], "could not be read as text"),
        "missing file": ([str(tmp_path / "nowhere.xml")], "does not exist"),
    }


def _value_cases(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    env = str(PENDULUM_9)
    return {
        "unknown estimator": (["analytc", env], "Did you mean 'analytic'"),
        "unknown env": (["analytic", "pendulm"], "Did you mean 'pendulum'"),
        "unknown preset": (["analytic", env, "--preset", "fastest"], "unknown preset of estimator 'analytic'"),
        "unknown metric": (["analytic", env, "--metric", "spearmn"], "Did you mean 'spearman'"),
        "negative seed": (["analytic", env, "--seed", "-1"], "--seed"),
        "horizon 0": (["analytic", env, "--horizon", "0"], "--horizon"),
        "zero noise": (["analytic", env, "--noise-std", "0"], "--noise-std"),
        "negative noise": (["analytic", env, "--noise-std", "-0.1"], "--noise-std"),
        "non-finite power": (["analytic", env, "--power", "inf"], "--power"),
        "NaN power": (["analytic", env, "--power", "nan"], "--power"),
        "zero timeout": (["analytic", env, "--timeout", "0"], "--timeout"),
        "unknown device": (["analytic", env, "--device", "tpu"], "--device"),
        "zero threads": (["analytic", env, "--threads", "0"], "--threads"),
        "override with leaderboard": (["analytic", env, "--horizon", "2", "--leaderboard", str(tmp_path / "lb")],
                                      "leaderboard rows"),
        "results folder not writable": (["analytic", env, "--out", str(blocker / "runs")], "not writable"),
        "leaderboard folder not writable": (["analytic", env, "--leaderboard", str(blocker / "lb")],
                                            "--leaderboard folder"),
    }


def _assert_nothing_written(out: Path) -> None:
    leftovers = [p.name for p in out.iterdir()] if out.exists() else []
    assert leftovers == [], f"a rejected run left {leftovers} in {out}"


SCENE_CASES = ("not XML", "empty file", "unknown attribute", "missing actuator", "missing channel block",
               "inconsistent channel block", "include loop", "binary file", "missing file")
VALUE_CASES = ("unknown estimator", "unknown env", "unknown preset", "unknown metric", "negative seed", "horizon 0",
               "zero noise", "negative noise", "non-finite power", "NaN power", "zero timeout", "unknown device",
               "zero threads", "override with leaderboard", "results folder not writable",
               "leaderboard folder not writable")


@pytest.mark.parametrize("case", SCENE_CASES)
def test_malformed_scenes_are_rejected_by_name(tmp_path, case):
    args, expected = _scene_cases(tmp_path)[case]
    out = tmp_path / "runs"
    result = CliRunner().invoke(main, ["run", "analytic", *args, "--out", str(out), "--no-progress"])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert lines[0].startswith("error: ") and expected in result.stderr
    assert Path(args[0]).name in lines[0]  # the message names the file at fault
    assert "Traceback" not in result.output
    _assert_nothing_written(out)


@pytest.mark.parametrize("case", VALUE_CASES)
def test_bad_names_and_values_are_rejected_before_anything_is_written(tmp_path, case):
    args, expected = _value_cases(tmp_path)[case]
    out = tmp_path / "runs"
    if "--out" not in args:
        args = [*args, "--out", str(out)]
    result = CliRunner().invoke(main, ["run", *args, "--no-progress"])
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith("error: ") and expected in result.stderr, result.stderr
    assert "Traceback" not in result.output
    _assert_nothing_written(out)
    assert not (tmp_path / "lb").exists()


def test_a_bad_plugin_timeout_setting_is_named(monkeypatch):
    from empbench.contract import registry as plugins

    monkeypatch.setenv("EMPBENCH_PLUGIN_TIMEOUT", "soon")
    with pytest.raises(plugins.EmpbenchError, match="EMPBENCH_PLUGIN_TIMEOUT"):
        plugins.plugin_timeout()
