"""``[model] drag``: the controllers' drag model comes from the config, checked at the boundary."""

import pytest

from quadilc.control.controllers import drag_from_vehicle
from quadilc.experiments.config import ConfigError, parse_config

RIGID = {"vehicle": {"preset": "paper", "plant": "rigid-body", "aerodynamics": True},
         "experiment": {"controllers": ["mpc"], "trials": 1}}


def test_vehicle_drag_is_the_flown_vehicles_linear_rotor_drag():
    cfg = parse_config({**RIGID, "model": {"drag": "vehicle"}})
    assert cfg.drag == pytest.approx(drag_from_vehicle(cfg.scenario.params))
    assert min(cfg.drag) > 0.0
    assert cfg.controller("mpc").settings.drag == cfg.drag


def test_no_drag_table_means_no_drag_model():
    cfg = parse_config(RIGID)
    assert cfg.drag == (0.0, 0.0, 0.0)
    assert cfg.controller("mpc").settings.drag == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("doc", "message"), [
    ({"vehicle": {"preset": "paper"}, "model": {"drag": "vehicle"}}, "model.drag: 'vehicle' needs"),
    ({**RIGID, "model": {"drag": [1.0, 2.0]}}, "model.drag: expected"),
    ({**RIGID, "model": {"drag": [1.0, -2.0, 0.0]}}, "model.drag: expected"),
    ({**RIGID, "model": {"drag": [1.0, float("nan"), 0.0]}}, "model.drag"),
    ({**RIGID, "model": {"drag": [0.5, 0.5, 0.8]},
      "experiment": {"controllers": ["se3"], "trials": 1}}, "model.drag: controller 'se3'"),
])
def test_bad_drag_is_one_line_naming_model_drag(doc, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        parse_config(doc)
