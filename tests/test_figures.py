"""Figures fit for a paper: every figure empbench draws from the committed results passes the style check (no
overlapping text, fonts readable at a 3.5 in column, data inside its axes, not under a legend, axes fitted to the
data), has a PDF beside its PNG, regenerates byte for byte, and gives each estimator the same colour everywhere;
and the check itself finds each kind of problem."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from empbench.viewing import style

REPO = Path(__file__).resolve().parents[1]


def _regenerate(root: Path) -> list[Path]:
    from empbench.boards.leaderboard import regenerate
    from empbench.rl.leaderboard import regenerate_downstream
    from empbench.suite.board import regenerate_suite

    return [*regenerate(root), *filter(None, [regenerate_downstream(root)]), *regenerate_suite(root)]


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not any((REPO / "leaderboards" / "results").glob("*/*/*.json")):
        pytest.skip("no committed results")
    root = tmp_path_factory.mktemp("figures") / "leaderboards"
    shutil.copytree(REPO / "leaderboards", root)
    return root


@pytest.fixture(scope="module")
def drawn(board: Path) -> dict:
    """Regenerate the copied leaderboards, recording what the check said about every figure drawn."""
    mp = pytest.MonkeyPatch()
    mp.setenv(style.CHECK_ENV, "1")
    seen: list[dict] = []
    real = style.check

    def recording(fig):  # noqa: ANN001, ANN202
        problems = real(fig)
        title = fig.get_suptitle() or " / ".join(a.get_title() for a in fig.axes)
        seen.append({"title": title, "problems": problems, "colours": style.tagged_colours(fig)})
        return problems

    mp.setattr(style, "check", recording)
    try:
        written = _regenerate(board)
    finally:
        mp.undo()
    return {"written": written, "seen": seen}


def test_every_generated_figure_passes_the_check(drawn):
    pngs = [p for p in drawn["written"] if p.suffix == ".png"]
    assert len(pngs) >= 5  # pendulum and double_tunnel (accuracy, gallery) and the suite
    assert len(drawn["seen"]) == len(pngs), "every figure written went through the check"
    problems = {f["title"]: f["problems"] for f in drawn["seen"] if f["problems"]}
    assert not problems


def test_every_png_written_has_a_pdf_beside_it(drawn):
    written = set(drawn["written"])
    for png in (p for p in written if p.suffix == ".png"):
        pdf = png.with_suffix(".pdf")
        assert pdf in written and pdf.read_bytes()[:5] == b"%PDF-", f"{png.name} has no PDF beside it"


def test_the_committed_figures_each_have_a_pdf():
    pngs = sorted((REPO / "leaderboards").glob("*.png"))
    assert pngs
    assert [p.name for p in pngs if not p.with_suffix(".pdf").is_file()] == []


def test_a_regenerate_gives_the_committed_files_byte_for_byte(drawn, board):
    # every table and figure (PNG and PDF) drawn from the committed results is the committed file: none is stale,
    # and drawing is deterministic (a different byte anywhere, a date or a random id, fails here)
    written = drawn["written"]
    assert {p.suffix for p in written} >= {".md", ".png", ".pdf"}
    stale = [str(p.relative_to(board)) for p in written
             if p.read_bytes() != (REPO / "leaderboards" / p.relative_to(board)).read_bytes()]
    assert stale == [], "stale or non-deterministic: run `empbench leaderboard` and commit"


def test_each_estimator_has_one_colour_in_every_figure(drawn):
    per_figure = [f["colours"] for f in drawn["seen"] if f["colours"]]
    assert len(per_figure) >= 3
    where: dict[str, set[str]] = {}
    counted: dict[str, int] = {}
    for colours in per_figure:
        for name, found in colours.items():
            assert len(found) == 1, f"{name} has {sorted(found)} in one figure"
            where.setdefault(name, set()).update(found)
            counted[name] = counted.get(name, 0) + 1
        # unrelated estimators never share a colour (the palette has a colour for each installed one)
        assert len({next(iter(c)) for c in colours.values()}) == len(colours)
    shared = [n for n, k in counted.items() if k >= 2]
    assert {"analytic", "reference", "latent-state"} <= set(shared)  # in the boards and in the suite
    from matplotlib.colors import to_hex

    for name in shared:
        assert where[name] == {to_hex(style.estimator_colour(name))}, f"{name} changes colour between figures"


# ------------------------------------------------------------------------------------------ the check itself
def _figure(width: float = 4.0):  # noqa: ANN202
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 3.0), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots()


def _checked(fig) -> list[str]:  # noqa: ANN001
    return style.check(style.layout(fig))


def test_a_clean_figure_passes():
    with style.figure_style():
        fig, ax = _figure()
        ax.plot([0.0, 1.0, 2.0], [0.0, 1.0, 0.5], label="a")
        ax.set_xlabel("x (m)")
        fig.legend(loc="outside lower center")
        assert _checked(fig) == []


@pytest.mark.parametrize("spoil, expected", [
    (lambda fig, ax: (ax.text(1.0, 0.5, "one"), ax.text(1.0, 0.5, "two")), "overlaps"),
    (lambda fig, ax: ax.set_xlabel("tiny", fontsize=3), "pt at 3.5 in wide"),
    (lambda fig, ax: fig.text(0.8, 0.5, "a long note that runs off the right edge of the figure"),
     "outside the figure"),
    (lambda fig, ax: ax.set_ylim(0.0, 0.6), "outside its axes"),
    (lambda fig, ax: ax.legend(loc="center"), "legend covers data"),
    (lambda fig, ax: ax.set_xlim(-10.0, 10.0), "spans"),
])
def test_the_check_finds_each_kind_of_problem(spoil, expected):
    with style.figure_style():
        fig, ax = _figure()
        ax.plot([0.0, 0.5, 1.0, 1.5, 2.0], [0.0, 0.5, 1.0, 0.5, 0.0], label="data")
        ax.scatter([1.0], [0.5], label="point")
        spoil(fig, ax)
        problems = _checked(fig)
    assert any(expected in p for p in problems), problems


def test_a_wide_figure_needs_scaled_fonts():
    for scaled, ok in ((None, False), (9.0, True)):
        with style.figure_style(scaled):
            fig, ax = _figure(width=9.0)
            ax.plot([0.0, 1.0], [0.0, 1.0], label="a")
            ax.set_title("title")
            problems = _checked(fig)
        assert (problems == []) is ok, problems


def test_encode_raises_on_a_problem_only_when_asked(monkeypatch):
    def bad():  # noqa: ANN202
        fig, ax = _figure()
        ax.text(0.5, 0.5, "one")
        ax.text(0.5, 0.5, "two")
        return fig

    with style.figure_style():
        monkeypatch.setenv(style.CHECK_ENV, "1")
        with pytest.raises(AssertionError, match="overlaps"):
            style.encode(bad())
        monkeypatch.delenv(style.CHECK_ENV)
        out = style.encode(bad())
    assert out["png"][:4] == b"\x89PNG" and out["pdf"][:5] == b"%PDF-"
    assert b"CreationDate" not in out["pdf"] and b"Matplotlib" not in out["pdf"]


@pytest.mark.parametrize("lo, hi", [(0.7, 3.3), (0.4, 6.5), (25.0, 4225.0), (1e-4, 20.0), (1.0, 5.0), (0.13, 50.0)])
@pytest.mark.parametrize("width", [2.0, 4.0])
def test_log_tick_labels_never_collide(lo, hi, width):
    with style.figure_style():
        fig, ax = _figure(width)
        ax.scatter([lo, hi], [lo, hi])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        style.log_ticks(ax.xaxis)
        style.log_ticks(ax.yaxis)
        problems = _checked(fig)
        labelled = [t for t in ax.xaxis.get_majorticklocs() if lo <= t <= hi]
    assert problems == [] and len(labelled) >= 2, (problems, labelled)


def test_estimator_colours_come_from_the_registry():
    from empbench.contract.registry import get_plugins

    plugins = get_plugins()
    names = sorted(plugins.estimators)
    colours = [style.estimator_colour(n) for n in names]
    assert style.estimator_colour(plugins.reference().name) == style.REFERENCE
    if len(names) <= len(style.ESTIMATOR_SERIES) + 1:
        assert len(set(colours)) == len(names)
    assert style.estimator_colour("not-an-installed-estimator") == style.MASKED


def test_fonts_scale_with_the_width():
    assert style.rc(3.5) == style.rc(None) == style.rc(style.native_width())
    wide = style.rc(2 * style.native_width())
    assert min(wide[k] for k in style.FONT_KEYS) * style.COLUMN_IN / (2 * style.native_width()) >= style.MIN_PT
    assert np.isclose(wide["axes.titlesize"], 2 * style.RC["axes.titlesize"])
