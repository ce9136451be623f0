"""Each value a config cannot fly is refused by a one-line ConfigError that names its field."""

import copy
import math
import tomllib
from pathlib import Path

import pytest

from quadilc.experiments.config import ConfigError, parse_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
RAW = tomllib.loads((CONFIGS / "paper.toml").read_text())


def _with(section, key, value, base=RAW):
    doc = copy.deepcopy(base)
    doc.setdefault(section, {})[key] = value
    return doc


def _refusal(doc):
    """The one-line message ``parse_config`` refuses ``doc`` with, without the ``config.``
    root a non-finite number anywhere in the document is named from."""
    with pytest.raises(ConfigError) as info:
        parse_config(doc)
    msg = str(info.value)
    assert "\n" not in msg, msg
    return msg.removeprefix("config.")


@pytest.mark.parametrize("value", [0, 0.0, -0.5, math.nan, math.inf, "1"])
def test_a_stop_distance_that_is_not_a_positive_distance_is_refused(value):
    assert _refusal(_with("bounds", "stop_distance", value)).startswith("bounds.stop_distance: ")


def test_a_positive_stop_distance_is_the_scenario_s():
    cfg = parse_config(_with("bounds", "stop_distance", 0.25))
    assert cfg.scenario.bounds.stop_distance == 0.25
    assert parse_config(RAW).scenario.bounds.stop_distance is None


@pytest.mark.parametrize("section,key", [("grid", "duration"), ("grid", "control_period"),
                                         ("bounds", "max_position_error"),
                                         ("bounds", "max_tilt"), ("bounds", "floor"),
                                         ("model", "mass_scale"), ("model", "inertia_scale"),
                                         ("vehicle", "thrust_to_weight"),
                                         ("limits", "max_memory_gb")])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_non_finite_number_is_refused_naming_its_field(section, key, value):
    assert _refusal(_with(section, key, value)).startswith(f"{section}.{key}: ")


@pytest.mark.parametrize("value", [1.797693134862316e306, 1.7976931348623157e308, 1e300])
def test_a_huge_duration_is_refused_naming_grid_duration(value):
    msg = _refusal(_with("grid", "duration", value))
    assert msg.startswith("grid.duration: ") and "max_steps" in msg


@pytest.mark.parametrize("value", [5e-324, 1e-310, 0.0, -500.0, 7.0])
def test_an_autopilot_rate_that_does_not_divide_the_plant_rate_is_refused(value):
    # 5e-324 Hz once raised ZeroDivisionError, 1e-310 Hz OverflowError
    doc = _with("autopilot", "rate_hz", value)
    doc["autopilot"]["mode"] = "rates"
    assert _refusal(doc).startswith("autopilot.rate_hz: ")


def test_an_autopilot_rate_that_divides_the_plant_rate_is_accepted():
    doc = _with("autopilot", "rate_hz", 500.0)
    doc["autopilot"]["mode"] = "rates"
    doc["experiment"]["controllers"] = ["pid"]
    assert parse_config(doc).scenario.autopilot.rate_hz == 500.0


def test_noise_and_a_state_estimator_together_are_refused_naming_noise():
    doc = copy.deepcopy(RAW)
    doc["noise"] = {"std": 0.01}
    doc["estimator"] = {}
    assert _refusal(doc).startswith("noise: ")


def test_a_config_without_bounds_flies_with_the_library_s_default_bounds():
    from quadilc.sim.runner import SafetyBounds

    doc = copy.deepcopy(RAW)
    doc.pop("bounds", None)
    assert parse_config(doc).scenario.bounds == SafetyBounds()
    doc["bounds"] = {}
    assert parse_config(doc).scenario.bounds == SafetyBounds()


def test_a_config_without_grid_flies_the_library_s_default_grid():
    from quadilc.sim.grid import TimeGrid

    doc = copy.deepcopy(RAW)
    doc.pop("grid", None)
    grid = parse_config(doc).scenario.grid
    default = TimeGrid()
    assert (grid.duration, grid.control_period, grid.plant_substeps) == (
        default.duration, default.control_period, default.plant_substeps)



@pytest.mark.parametrize("duration", [0.5, 0.02])
def test_a_short_positive_duration_is_flown_as_given(duration):
    grid = parse_config(_with("grid", "duration", duration)).scenario.grid
    assert grid.duration == duration


def test_a_directory_given_as_a_config_is_named_as_one(tmp_path):
    from quadilc.experiments.config import load_config

    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(ConfigError, match="dir.toml: is a directory, expected a TOML file"):
        load_config(tmp_path / "dir.toml")


@pytest.mark.parametrize("key,value", [("name", 5), ("name", ["a"]), ("description", 7)])
def test_a_name_or_description_that_is_not_a_string_is_refused(key, value):
    doc = copy.deepcopy(RAW)
    doc[key] = value
    assert _refusal(doc).startswith(f"{key}: expected a string")
