"""The scenario tables of the vehicle-realism features: plant, autopilot, latency, estimator,
trial variation. Each is parsed into its typed object; every mistake is one line naming it."""

import tomllib
from pathlib import Path

import pytest

from quadilc.experiments.config import ConfigError, load_config, parse_config
from quadilc.learning.start import StartSettings
from quadilc.plant.rigid_body import RigidBodyParams
from quadilc.sim.autopilot import AutopilotSettings
from quadilc.sim.external import ExternalPlant
from quadilc.sim.sensing import Latency, StateEstimator, TrialVariation

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def base(**tables):
    raw = tomllib.loads((CONFIGS / "paper.toml").read_text())
    raw["experiment"]["controllers"] = ["mpc", "mpc-ilc"]
    raw.update(tables)
    return raw


def test_the_shipped_feature_configs_parse_into_their_objects():
    cfg = load_config(CONFIGS / "vehicle.toml")
    assert isinstance(cfg.scenario.latency, Latency) and cfg.scenario.latency.delay == 0.02
    assert isinstance(cfg.scenario.estimator, StateEstimator)
    cfg = load_config(CONFIGS / "trial-variation.toml")
    assert isinstance(cfg.scenario.variation, TrialVariation)
    assert cfg.scenario.variation.thrust_drift == -0.01
    assert cfg.controller("mpc-ilc").start == StartSettings()  # corrects for its start
    cfg = load_config(CONFIGS / "autopilot.toml")
    assert isinstance(cfg.scenario.autopilot, AutopilotSettings) and cfg.output == "rates"
    assert cfg.controller("mpc-ilc").feedback.bundle.output == 1  # emits rate setpoints
    cfg = load_config(CONFIGS / "rigid-body.toml")
    assert isinstance(cfg.scenario.params, RigidBodyParams)
    assert cfg.scenario.params.motor_time_constant == 0.03


def test_seeds_left_out_are_derived_and_recorded():
    a = parse_config(base(latency={"delay": 0.01, "jitter": 0.01}))
    b = parse_config(base(latency={"delay": 0.01, "jitter": 0.01}, experiment={
        "trials": 5, "controllers": ["mpc"], "seed": 3}))
    assert a.scenario.latency.seed != b.scenario.latency.seed
    assert a.raw["latency"]["seed"] == a.scenario.latency.seed


@pytest.mark.parametrize("tables,key", [
    ({"latency": {"delay": -1.0}}, "latency.delay"),
    ({"latency": {"lag": 0.1}}, "latency.lag"),
    ({"estimator": {"gyro_bias": [0.1, 0.2]}}, "estimator.gyro_bias"),
    ({"variation": {"thrust_drift": 2.0}}, "variation.thrust_drift"),
    ({"autopilot": {"mode": "velocity"}}, "autopilot.mode"),
    ({"autopilot": {"mode": "rates", "rate_hz": 300.0}}, "autopilot.rate_hz"),
    ({"vehicle": {"preset": "paper", "plant": "blimp"}}, "vehicle.plant"),
    ({"vehicle": {"preset": "paper", "layout": "x"}}, "vehicle.layout"),
    ({"vehicle": {"preset": "paper", "plant": "rigid-body", "layout": "h"}}, "vehicle.layout"),
    ({"vehicle": {"preset": "paper-literal", "plant": "rigid-body"}}, "vehicle.max_rotor_thrust"),
])
def test_mistakes_are_one_line_naming_the_key(tables, key):
    with pytest.raises(ConfigError) as exc:
        parse_config(base(**tables))
    assert str(exc.value).startswith(key + ":"), str(exc.value)
    assert "\n" not in str(exc.value)


def test_a_feedback_law_that_emits_moments_only_is_refused_behind_an_autopilot():
    raw = base(autopilot={"mode": "rates"})
    raw["experiment"]["controllers"] = ["se3"]
    with pytest.raises(ConfigError, match="^autopilot.mode: controller 'se3'"):
        parse_config(raw)


def test_rotorpy_is_an_external_plant_with_its_own_inner_loop():
    pytest.importorskip("rotorpy")
    cfg = load_config(CONFIGS / "rotorpy.toml")
    assert isinstance(cfg.scenario.params, ExternalPlant)
    assert cfg.scenario.params.command == "moments"
    raw = tomllib.loads((CONFIGS / "rotorpy.toml").read_text())
    raw["autopilot"] = {"mode": "rates"}
    assert parse_config(raw).scenario.params.command == "rates"
    raw["autopilot"] = {"mode": "rates", "rate_gain": 7.0}  # RotorPy's cmd_ctbr gain k_w
    assert parse_config(raw).scenario.params.plant.quad_params["k_w"] == 7.0
    raw["autopilot"] = {"mode": "rates", "rate_integral": 5.0}
    with pytest.raises(ConfigError, match="^autopilot.rate_integral: RotorPy"):
        parse_config(raw)
