"""The figures: no empty axis, every axis labelled with its unit, one colour per controller,
readable when a controller diverges, a panel only when it has data."""

import re
from dataclasses import dataclass, field

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from quadilc.control.base import ControlDiagnostics
from quadilc.report.palette import DESIRED_COLOR, FIRST_TRIAL_COLOR, KNOWN, controller_colors
from quadilc.report.plots import DPI, error_figure, figures, learning_figure, paths_figure, plot_all
from quadilc.sim.result import ExitKind, ExitStatus, TrialResult

UNIT = re.compile(r"\S.*\(([^()]+)\)$")  # "what (unit)"
COUNTS = {"trial"}  # axes that count trials have no unit


@dataclass
class Run:
    trials: list[TrialResult]


@dataclass
class Result:
    runs: dict[str, Run] = field(default_factory=dict)


def lemniscate(t):
    w = np.pi / 5
    s, c = np.sin(w * t), np.cos(w * t)
    return np.stack([6 * s * c / (1 + s**2), 4 * c / (1 + s**2), np.sin(w * t)], axis=1)


def trial(j, scale, *, duration=10.0, stop=None, diag=None):
    """A logged trial whose position error has amplitude ``scale`` m (a smooth wobble)."""
    end = duration if stop is None else stop
    times = np.arange(0.0, end + 1e-9, 0.01)
    ref = lemniscate(times)
    wobble = scale * np.stack([np.sin(3 * times), np.cos(2 * times), np.sin(times)], axis=1)
    states = np.zeros((len(times), 12))
    states[:, :3] = ref + wobble * (1 - np.exp(-times))[:, None]
    status = ExitStatus(ExitKind.COMPLETED) if stop is None else \
        ExitStatus(ExitKind.STOPPED, stop, "safety stop")
    k = len(times) - 1
    return TrialResult(times=times, states=states, reference=ref, reference_yaw=np.zeros(k + 1),
                       inputs=np.tile([7.84, 0, 0, 0], (k, 1)), applied_inputs=np.zeros((k, 4)),
                       disturbances=np.zeros((k, 6)), status=status, trial=j,
                       diagnostics=diag or ControlDiagnostics())


def experiment(names=("pid", "mpc", "mpc-ilc", "mpc-ilc-paper", "smc-ilc", "robust-ilc"),
               trials=5):
    """Six controllers: one converges to ~1 mm, one diverges to ~3 m, the others hold."""
    scales = {"mpc-ilc": lambda j: 0.05 * 0.3**j, "mpc-ilc-paper": lambda j: 0.05 * 2.2**j}
    return Result({n: Run([trial(j, scales.get(n, lambda j: 0.05)(j)) for j in range(trials)])
                   for n in names})


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def labels(ax):
    """The axis labels of ``ax``; a stacked panel's x label is the one of the panel it shares
    its x axis with (only the bottom one is written)."""
    x = ax.get_xlabel() or next((s.get_xlabel() for s in ax.get_shared_x_axes().get_siblings(ax)
                                 if s.get_xlabel()), "")
    out = [x, ax.get_ylabel()]
    if hasattr(ax, "get_zlabel"):
        out.append(ax.get_zlabel())
    return out


def check_axes(fig: Figure) -> None:
    assert fig.axes, "a figure without axes"
    for ax in fig.axes:
        assert ax.has_data(), f"empty axis: {ax.get_title()!r}"
        for label in labels(ax):
            assert label in COUNTS or UNIT.match(label), \
                f"axis label {label!r} of {ax.get_title()!r} gives no unit"


@pytest.mark.parametrize("result", [
    experiment(), experiment(trials=1), experiment(names=("mpc", "my-controller")),
    Result({"mpc-ilc": Run([trial(0, 0.1, stop=2.0), trial(1, 0.05, stop=6.0), trial(2, 0.01)]),
            "mpc-ilc-kf": Run([trial(j, 0.1 / (j + 1), diag=ControlDiagnostics(
                repeating_error=0.1 / (j + 1), constraint_activity=0.2,
                rolled_back=j == 1, learning_gain=1.0 if j < 2 else 0.5)) for j in range(3)])}),
], ids=["paper-like", "one-trial", "unknown-name", "diagnostics"])
def test_no_saved_figure_has_an_empty_axis_and_every_axis_gives_its_unit(result, tmp_path):
    figs = figures(result)
    assert set(figs) >= {"path3d.png", "error.png", "convergence.png", "inputs.png"}
    for fig in figs.values():
        check_axes(fig)
    # and what plot_all saves is exactly these figures
    written = plot_all(result, tmp_path)
    assert sorted(p.name for p in written) == sorted(figs)
    assert all(p.stat().st_size > 5000 for p in written)


def colours_in(fig: Figure) -> set[str]:
    from matplotlib.colors import to_hex

    return {to_hex(line.get_color()) for ax in fig.axes for line in ax.get_lines()}


def legend_colours(fig: Figure) -> dict[str, str]:
    from matplotlib.colors import to_hex

    out = {}
    for leg in fig.legends:
        for handle, text in zip(leg.legend_handles, leg.get_texts(), strict=True):
            if isinstance(handle, Line2D) and handle.get_linestyle() != "None":
                out[text.get_text().split("\n")[0]] = to_hex(handle.get_color())
    return out


def test_one_colour_per_controller_in_every_figure_and_the_html_page():
    result = experiment(names=("pid", "mpc", "mpc-ilc", "mpc-ilc-paper", "smc-ilc",
                               "robust-ilc", "mine"))
    palette = controller_colors(result.runs)
    assert len(set(palette.values())) == len(palette)
    assert DESIRED_COLOR not in palette.values() and FIRST_TRIAL_COLOR not in palette.values()
    for filename, fig in figures(result).items():
        drawn = colours_in(fig) - {DESIRED_COLOR, FIRST_TRIAL_COLOR}
        assert drawn == set(palette.values()), filename
        if filename != "path3d.png":
            assert legend_colours(fig) == palette, filename
    # the path panels: each titled by its controller and drawn in its colour
    from matplotlib.colors import to_hex

    fig = paths_figure(result)
    for ax in fig.axes:
        name = ax.get_title().split("\n")[0]
        last = [to_hex(line.get_color()) for line in ax.get_lines()][-1]
        assert last == palette[name]
    from quadilc.report.html import report_html

    @dataclass
    class Named(Result):
        name: str = "t"
        raw_config: dict = field(default_factory=dict)

    page = report_html(Named(result.runs))
    import json

    data = json.loads(page.split('type="application/json">')[1].split("</script>")[0])
    assert {c["name"]: c["color"] for c in data["controllers"]} == palette
    assert data["first"] == FIRST_TRIAL_COLOR and data["desired"] == DESIRED_COLOR


def test_known_controllers_keep_their_colour_whatever_else_is_flown():
    assert controller_colors(["mpc-ilc"])["mpc-ilc"] == KNOWN["mpc-ilc"]
    assert controller_colors(["pid", "x", "mpc-ilc"])["mpc-ilc"] == KNOWN["mpc-ilc"]
    many = controller_colors([f"c{i}" for i in range(3)])
    assert len(set(many.values())) == 3


def test_error_figure_stays_readable_when_one_controller_diverges():
    result = experiment()
    fig = error_figure(result)
    last = fig.axes[-1]
    assert last.get_title().startswith("trial 5")
    good = np.linalg.norm(result.runs["mpc-ilc"].trials[-1].position_error, axis=1)
    bad = np.linalg.norm(result.runs["mpc-ilc-paper"].trials[-1].position_error, axis=1)
    assert bad.max() > 1000 * np.median(good[good > 0])  # the scenario: 3 m beside 1 mm
    lo, hi = last.get_ylim()
    # the converging controller's typical error sits in the plotted range, above its floor
    # by at least a tenth of the figure's height on a log scale
    assert last.get_yscale() == "log"
    frac = (np.log10(np.median(good[good > 0])) - np.log10(lo)) / (np.log10(hi) - np.log10(lo))
    assert frac > 0.1 and hi >= bad.max()


def test_an_early_end_is_marked_and_named():
    result = Result({"mpc": Run([trial(0, 0.1, stop=3.0), trial(1, 0.1)])})
    fig = error_figure(result)
    assert "trial 1 stopped at 3.0 s" in " ".join(legend_colours(fig)) or any(
        "stopped at 3.0 s" in t.get_text() for leg in fig.legends for t in leg.get_texts())
    assert any(line.get_marker() == "x" for line in fig.axes[0].get_lines())


def test_learning_panels_appear_only_with_data():
    plain = learning_figure(experiment())
    assert [ax.get_title() for ax in plain.axes] == ["worst position error"]
    result = Result({
        "mpc-ilc": Run([trial(0, 0.1, stop=2.0), trial(1, 0.05)]),
        "mpc-ilc-constrained": Run([trial(j, 0.1, diag=ControlDiagnostics(
            constraint_activity=0.1 * j)) for j in range(2)])})
    titles = [ax.get_title() for ax in learning_figure(result).axes]
    assert titles == ["worst position error", "horizon flown", "learning-update constraints"]


def test_path_figure_is_a_grid_of_panels_large_enough_to_read():
    fig = paths_figure(experiment())
    fig.canvas.draw()  # constrained layout places the panels when drawn
    w, h = fig.get_size_inches() * DPI
    assert w <= 1600 and h <= 1200  # fits a screen at 100 %
    for ax in fig.axes:
        bbox = ax.get_position()
        assert bbox.width * w >= 350 and bbox.height * h >= 300


def test_figures_rendered_side_by_side_are_the_ones_rendered_in_turn(tmp_path):
    result = experiment()
    (tmp_path / "serial").mkdir()
    (tmp_path / "forked").mkdir()
    serial = plot_all(result, tmp_path / "serial", workers=1)
    forked = plot_all(result, tmp_path / "forked", workers=3)
    assert [p.name for p in forked] == [p.name for p in serial]
    for a, b in zip(serial, forked, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_figures_started_in_the_background_are_the_ones_rendered_in_turn(tmp_path):
    from quadilc.report.plots import start_figures

    result = experiment()
    (tmp_path / "serial").mkdir()
    (tmp_path / "started").mkdir()
    serial = plot_all(result, tmp_path / "serial", workers=1)
    with start_figures(result, tmp_path / "started", workers=2) as pending:
        (tmp_path / "started" / "rmse.csv").write_text("written meanwhile")
        started = pending.wait()
    assert [p.name for p in started] == [p.name for p in serial]
    for a, b in zip(serial, started, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_a_figure_that_fails_in_a_renderer_fails_the_wait(tmp_path, monkeypatch):
    import quadilc.report.plots as plots

    def broken(result):
        raise ValueError("no data for this figure")

    monkeypatch.setitem(plots._BUILDERS, "error.png", broken)
    pending = plots.start_figures(experiment(trials=2), tmp_path, workers=2)
    with pytest.raises(ValueError, match="no data for this figure"):
        pending.wait()
