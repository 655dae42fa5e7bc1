"""Cost curves: fit and evaluation time of every built-in estimator against grid states, horizon k, actuators nu
and degrees of freedom.

    .venv/bin/python benchmarks/bench_scaling.py [--max-side 65] [--write docs/performance.md]

Three sweeps on the pendulum and one on the suite's linear chains (one thread for torch, the scene's two rollout
threads for MuJoCo):

* grid states n = side^2 (learned estimators: fitted once, evaluation best of 3), side in 5, 9, 17, 33, 65 (the
reference stops at ``--reference-max-side``, 33 by
  default: bench_reference.py --grid65 times its 65 x 65 grid): evaluation seconds of the estimator;
* horizon k = 1..5 (``Scene.with_channel(horizon=k)``), 81 grid states: fit + evaluation seconds;
* actuators nu = 1..4: the same hinge driven by nu motors (gear 2/nu each, so the same total torque), k = 2,
  81 grid states: fit + evaluation seconds;
* degrees of freedom n = 1, 2, 4, 8: the suite's chain of n point masses on springs (``empbench.suite.linear``,
  positions observed, one actuator, k = 5, 2 levels: M = 32 sequences whatever n is), 1,089 states drawn from its
  reset box: fit + evaluation seconds. What grows is the state dimension alone (the reference's quadrature and
  distance matrix, the learned networks' input and output widths).

The reference uses a fixed alphabet on the k and nu sweeps (3 levels on k, 2 levels on nu) so that its
M = L^(k*nu) sequences per state grow cleanly. The learned estimators run their ``tiny`` presets from the
*state* (their cost at these budgets is a few seconds; the pixel path adds rendering, measured by
bench_render.py), so their fit times are the floor of a real fit, not a real fit. Every point is one
measurement on a shared machine. For each curve the script fits log(time) = a log(x) + b by least squares and
reports a; for the reference it also fits time against M. ``--write`` replaces the table between the
``<!-- scaling:begin -->`` and ``<!-- scaling:end -->`` markers of that file and writes the log-log figure
beside it (performance.png and performance.pdf; every estimator in its empbench colour, each curve's fitted
exponent in its panel's legend).
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import numpy as np
import torch

import empbench  # noqa: F401, I001 - selects the GL backend before mujoco is imported
from empbench.contract.estimator import FitContext, StateBatch
from empbench.contract.scene import Scene
from empbench.sim.scenes import builtin_xml_path, load_scene
from empbench.suite.linear import LinearParams
from empbench.suite.linear import mjcf as linear_mjcf
from empbench_analytic import AnalyticEstimator
from empbench_latent.estimator import LatentEstimator
from empbench_reference.compute import reference_landscape
from empbench_variational.estimator import VariationalEstimator

ESTIMATORS = ("reference", "analytic", "latent-state", "variational-state")


def multi_motor_pendulum(nu: int) -> Scene:
    """The pendulum with its hinge driven by ``nu`` motors of gear 2/nu (same total torque range)."""
    xml = builtin_xml_path("pendulum").read_text()
    motors = "\n".join(f'    <motor name="torque{i}" joint="hinge" gear="{2 / nu!r}" ctrllimited="true" '
                       f'ctrlrange="-1 1"/>' for i in range(nu))
    xml = re.sub(r"<actuator>.*?</actuator>", f"<actuator>\n{motors}\n  </actuator>", xml, flags=re.S)
    ones = " ".join(["1"] * nu)
    lows = ones.replace(" ", " -")
    xml = xml.replace('name="empbench:action_low" data="-1"', f'name="empbench:action_low" data="-{lows}"')
    xml = xml.replace('name="empbench:action_high" data="1"', f'name="empbench:action_high" data="{ones}"')
    return Scene.from_xml_string(xml, name=f"pendulum-nu{nu}")


def linear_chain(dof: int) -> Scene:
    """The suite's linear chain of ``dof`` masses, positions observed, one actuator, k = 5 (M = 2^5 sequences)."""
    p = LinearParams(dof, 1, 5, 3.0, 0.3, 0.05, 5 / 3, observe="pos", levels=2)
    name = f"suite/linear-{dof}dof-k5"
    p.validate(name)
    return Scene.from_xml_string(linear_mjcf(p, name=name), name=name)


def build(name: str, scene: Scene):
    if name == "analytic":
        return AnalyticEstimator(scene)
    if name == "latent-state":
        return LatentEstimator(scene, preset="tiny", seed=0, observation="state")
    if name == "variational-state":
        return VariationalEstimator(scene, preset="tiny", seed=0, observation="state")
    raise ValueError(name)


def measure(name: str, scene: Scene, states: np.ndarray, *, levels: int | None = None) -> tuple[float, float]:
    """(fit seconds, evaluation seconds) of estimator ``name`` at ``states``."""
    if name == "reference":
        t = time.perf_counter()
        reference_landscape(scene, states, levels=levels, progress=False)
        return 0.0, time.perf_counter() - t
    est = build(name, scene)
    t = time.perf_counter()
    est.fit(FitContext(scene=scene, seed=0, progress=False))
    fit = time.perf_counter() - t
    batch = StateBatch.from_states(scene, states)
    evals = []
    for _ in range(1 if name == "analytic" else 3):  # the learned ones take milliseconds: best of 3
        t = time.perf_counter()
        est.evaluate(batch)
        evals.append(time.perf_counter() - t)
    return fit, min(evals)


def slope(x: list[float], y: list[float]) -> float:
    x, y = np.log(np.asarray(x, float)), np.log(np.maximum(np.asarray(y, float), 1e-6))
    return float(np.polyfit(x, y, 1)[0]) if len(x) > 1 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-side", type=int, default=65)
    ap.add_argument("--reference-max-side", type=int, default=33)
    ap.add_argument("--write", type=Path, default=None, help="docs/performance.md to update (table + figure)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    pend = load_scene("pendulum")
    sides = [s for s in (5, 9, 17, 33, 65) if s <= args.max_side]
    rows: list[tuple[str, str, str, float, str]] = []  # (estimator, axis, cost, exponent, points)
    curves: dict[str, dict[str, tuple[list[float], list[float]]]] = {"grid states": {}, "horizon k": {},
                                                                      "actuators nu": {},
                                                                      "degrees of freedom": {}}

    def record(axis: str, est: str, cost: str, xs: list[float], ts: list[float], extra: str = "") -> None:
        a = slope(xs, ts)
        pts = ", ".join(f"{x:g}: {t:.2f}" for x, t in zip(xs, ts))
        rows.append((est, axis, cost, a, pts + extra))
        curves[axis][f"{est} {cost}"] = (xs, ts)
        print(f"{est:<18} {axis:<13} {cost:<5} exponent {a:5.2f}   ({pts}){extra}", flush=True)

    # grid states
    for est in ESTIMATORS:
        xs, ts = [], []
        for side in sides:
            if est == "reference" and side > args.reference_max_side:
                continue
            states = pend.grid((side, side)).points
            ts.append(measure(est, pend, states)[1])
            xs.append(len(states))
        record("grid states", est, "eval", xs, ts)

    states81 = pend.grid((9, 9)).points
    # horizon k
    for est in ESTIMATORS:
        ks, fits, evals = [], [], []
        for k in range(1, 6):
            f, e = measure(est, pend.with_channel(horizon=k), states81, levels=3)
            ks.append(k), fits.append(f), evals.append(e)
        if est == "reference":
            m = [3.0**k for k in ks]
            record("horizon k", est, "eval", ks, evals, f"; against M = 3^k: exponent {slope(m, evals):.2f}")
        else:
            if est != "analytic":  # nothing to fit
                record("horizon k", est, "fit", ks, fits)
            record("horizon k", est, "eval", ks, evals)
    # actuators nu
    for est in ESTIMATORS:
        nus, fits, evals = [], [], []
        for nu in range(1, 5):
            scene = multi_motor_pendulum(nu).with_channel(horizon=2)
            f, e = measure(est, scene, states81, levels=2)
            nus.append(nu), fits.append(f), evals.append(e)
        if est == "reference":
            m = [4.0**nu for nu in nus]
            record("actuators nu", est, "eval", nus, evals, f"; against M = 2^(2 nu): exponent {slope(m, evals):.2f}")
        else:
            if est != "analytic":
                record("actuators nu", est, "fit", nus, fits)
            record("actuators nu", est, "eval", nus, evals)
    # degrees of freedom (state dimension) at a fixed alphabet
    rng = np.random.default_rng(0)
    for est in ESTIMATORS:
        dofs, fits, evals = [], [], []
        for dof in (1, 2, 4, 8):
            scene = linear_chain(dof)
            f, e = measure(est, scene, scene.sample_reset(rng, 1089), levels=2)
            dofs.append(dof), fits.append(f), evals.append(e)
        if est not in ("reference", "analytic"):
            record("degrees of freedom", est, "fit", dofs, fits)
        record("degrees of freedom", est, "eval", dofs, evals)

    if args.write:
        write(args.write, rows, curves)


AXIS_UNITS = {"grid states": "grid states n", "horizon k": "horizon k", "actuators nu": "actuators nu",
              "degrees of freedom": "degrees of freedom"}


def figure(rows, curves) -> dict[str, bytes]:
    """The log-log cost curves, one panel per axis, as PNG and PDF: one colour per estimator (its colour in every
    empbench figure), solid circles for evaluation and dashed squares for fitting, and each curve's fitted exponent
    a in its panel's legend (time ~ x^a)."""
    from empbench.viewing import style

    exponent = {(e, a, c): x for e, a, c, x, _ in rows}
    width = 5.6
    with style.figure_style(width) as plt:
        fig = plt.figure(figsize=(width, 7.4), layout="constrained")
        panels = fig.subfigures(2, 2).ravel()
        for sub, (axis, series) in zip(panels, curves.items()):
            ax = sub.subplots()
            xs_all, ts_all = [], []
            for label, (xs, ts) in series.items():
                est, cost = label.rsplit(" ", 1)
                ts = np.maximum(np.asarray(ts, dtype=float), 1e-4)
                line, = ax.plot(xs, ts, "o-" if cost == "eval" else "s--", color=style.estimator_colour(est), ms=3.5,
                                lw=1.2, label=f"{est} {cost}: a = {exponent[(est, axis, cost)]:.2f}")
                style.tag(line, est)
                xs_all += list(xs)
                ts_all += list(ts)
            ax.set_xscale("log")
            ax.set_yscale("log")
            for ax_, values in ((ax.xaxis, xs_all), (ax.yaxis, ts_all)):
                lim = style.fitted(values, log=True)
                if lim:
                    (ax.set_xlim if ax_ is ax.xaxis else ax.set_ylim)(*lim)
                    style.log_ticks(ax_, *lim)
            ax.set_xlabel(AXIS_UNITS.get(axis, axis))
            ax.set_ylabel("seconds")
            ax.grid(True, which="major", color=style.GRID_LINES)
            sub.legend(loc="outside lower center", ncol=1, frameon=False, title="fitted exponent a (time ~ x^a)")
        fig.suptitle(style.wrap("empbench cost curves: the pendulum, and the suite's linear chains for degrees of "
                                "freedom; learned estimators at their tiny presets, from the state", 0.95 * width,
                                style.size("title")))
        return style.encode(fig)


def write(doc: Path, rows, curves) -> None:
    table = ["| estimator | axis | cost | fitted exponent | points (x: seconds) |", "| --- | --- | --- | --- | --- |"]
    table += [f"| {e} | {a} | {c} | {x:.2f} | {p} |" for e, a, c, x, p in rows]
    text = doc.read_text()
    start, end = "<!-- scaling:begin -->", "<!-- scaling:end -->"
    if start not in text or end not in text:
        raise SystemExit(f"{doc} has no {start} ... {end} block to fill")
    png = doc.with_name("performance.png")
    for fmt, data in figure(rows, curves).items():  # performance.png, and performance.pdf beside it
        png.with_suffix(f".{fmt}").write_bytes(data)
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    doc.write_text(head + start + "\n" + "\n".join(table) + "\n" + end + tail)
    print(f"wrote the table into {doc} and the figure to {png} (and its PDF)")


if __name__ == "__main__":
    main()
