"""The review of a scenario's controllers: typed results, tables, files, refusals."""

import ast
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from quadilc.analysis.review import (
    Review,
    ReviewSettings,
    feedback_part,
    format_review,
    review,
    review_config,
    review_to_dict,
    write_review,
)
from quadilc.experiments.registry import make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial
from quadilc.sim.sensing import Latency

VEHICLE = QuadrotorParams.paper()
SCENARIO = Scenario(params=VEHICLE, reference=Lemniscate(), grid=TimeGrid(2.0, 0.01, 10),
                    latency=Latency(delay=0.02))
FAST = ReviewSettings(step_axes=("z",))


@dataclass(frozen=True)
class Config:
    scenario: Scenario
    model: QuadrotorParams
    controllers: tuple[str, ...]


@pytest.fixture(scope="module")
def result() -> Review:
    cfg = Config(SCENARIO, VEHICLE, ("mpc", "mpc-ilc", "pid"))
    ctl = make_controller("pid", SCENARIO.reference, VEHICLE, 0.01, 2.0)
    flown = [run_trial(SCENARIO, ctl, trial=j) for j in range(2)]
    return review_config(cfg, make_controller, FAST, {"pid": flown})


def test_learning_controllers_are_reviewed_through_their_feedback(result):
    by = {c.name: c for c in result.controllers}
    assert [c.name for c in result.controllers] == ["mpc", "mpc-ilc", "pid"]
    assert by["mpc-ilc"].learning and by["mpc-ilc"].feedback == "mpc"
    assert not by["mpc"].learning and by["mpc"].feedback == "mpc"
    assert by["mpc-ilc"].figures is by["mpc"].figures  # the shared law is analysed once
    assert by["pid"].figures is not by["mpc"].figures
    assert len(by["pid"].trials) == 2 and by["mpc"].trials == ()
    assert [s.axis for s in by["pid"].figures.steps] == ["z"]


def test_the_review_compares_the_latency_with_the_delay_margins(result):
    assert result.latency == pytest.approx(0.02)
    assert any("latency" in n for n in result.notes)
    data = review_to_dict(result)
    for entry, ctl in zip(data["controllers"], result.controllers, strict=True):
        dms = [c.margins.delay_margin for c in ctl.figures.loops.channels]
        assert entry["delay_margin"] == pytest.approx(min(dms))
        assert entry["delay_margin_left"] == pytest.approx(min(dms) - 0.02)
        assert entry["stable"] is True


def test_the_review_is_plain_json_and_a_table(result):
    data = json.loads(json.dumps(review_to_dict(result), allow_nan=False))
    pid = data["controllers"][2]
    loops = pid["figures"]["loops"]
    assert [c["channel"] for c in loops["channels"]] == data["channels"]
    m = result.controllers[2].figures.loops.channels[1].margins
    assert loops["channels"][1]["margins"]["phase_margin"] == pytest.approx(m.phase_margin)
    assert "loop" not in loops  # the linear models stay out of the file
    assert "trial" not in pid["figures"]["gust"]
    assert data["vehicle"]["max_rotor_thrust"] == pytest.approx(VEHICLE.max_rotor_thrust)
    text = format_review(result)
    for word in ("mpc-ilc [mpc]", "= mpc", "u2 roll", "PM deg", "DM-latency s", "Gust",
                 "The experiment's trials"):
        assert word in text, word


def test_write_review_never_replaces_a_file(result, tmp_path):
    json_path, txt_path = write_review(result, tmp_path)
    assert json.loads(json_path.read_text())["control_period"] == pytest.approx(0.01)
    assert txt_path.read_text() == format_review(result)
    txt_path.write_text("mine")
    json_path.unlink()
    with pytest.raises(ValueError, match="review.txt exists; not overwriting"):
        write_review(result, tmp_path)
    assert txt_path.read_text() == "mine" and not json_path.exists()
    with pytest.raises(ValueError, match="directory: .* is not a directory"):
        write_review(result, tmp_path / "absent")


def test_uncompiled_or_mismatched_controllers_are_refused():
    class PythonOnly:
        name = "mine"
        control_period = 0.01

        def compute(self, t, state):
            return np.zeros(4)

    with pytest.raises(ValueError, match="controllers: 'mine' has no compiled feedback law"):
        feedback_part(PythonOnly())
    with pytest.raises(ValueError, match="controllers: nothing to review"):
        review(SCENARIO, [])
    slow = make_controller("se3", SCENARIO.reference, VEHICLE, 0.02, 2.0)
    with pytest.raises(ValueError, match="runs at 0.02 s"):
        review(SCENARIO, [slow], FAST)
    with pytest.raises(ValueError, match="step_axes"):
        ReviewSettings(step_axes=("q",))


def test_analysis_imports_nothing_from_experiments_or_report():
    root = Path(__file__).resolve().parents[2] / "src" / "quadilc" / "analysis"
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert not name.startswith(("quadilc.experiments", "quadilc.report",
                                            "quadilc.cli")), (path.name, name)


def test_controllers_commanding_an_autopilot_are_refused():
    # a law whose settings ask for an autopilot's setpoints (``output`` other than moments)
    ctl = make_controller("pid", SCENARIO.reference, VEHICLE, 0.01, 2.0)

    class RateSetpoints:
        output = "rates"

    ctl.settings = RateSetpoints()
    with pytest.raises(ValueError, match="commands an autopilot's 'rates' setpoints"):
        feedback_part(ctl)
