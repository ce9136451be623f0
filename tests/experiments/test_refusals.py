"""Every input that cannot be flown is refused before flying: one line naming the field, exit 2,
and ``check`` refuses exactly what ``run`` refuses (issue 11, item 3)."""

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from quadilc.cli import main
from quadilc.experiments.config import ConfigError, Limits, parse_config
from quadilc.experiments.sweep import SweepError, load_sweep

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
PAPER = (CONFIGS / "paper.toml").read_text()
RAW = tomllib.loads(PAPER)


def _one_line_error(capsys, argv):
    """What the CLI printed for ``argv``, which must exit 2 with one line and no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _variant(tmp_path, old, new, name="bad.toml"):
    assert old in PAPER
    f = tmp_path / name
    f.write_text(PAPER.replace(old, new, 1))
    return f


# (replaced text, replacement, field the message must name)
CASES = [
    ("duration = 20.0", "duration = 1e9", "grid.duration"),
    ("plant_substeps = 10", "plant_substeps = 100000000", "grid.plant_substeps"),
    ("control_period = 0.01", "control_period = 1e-300", "grid.control_period"),
    ("control_period = 0.01", "control_period = 0.1", "grid.control_period"),
    ("trials = 5", "trials = 1e9", "experiment.trials"),
    ("trials = 5", "trials = 1000000000", "experiment.trials"),
    ('controllers = ["pid", "mpc",', 'controllers = ["mpc", "mpc",', "experiment.controllers"),
    ("seed = 0", "seed = 0\n[bounds]\nmax_tilt = -1", "bounds.max_tilt"),
    ("seed = 0", "seed = 0\n[bounds]\nstop_distance = 0", "bounds.stop_distance"),
    ("seed = 0", "seed = -1", "experiment.seed"),
    ('name = "paper"', 'name = 1979-05-27', "config.name"),
    ("seed = 0", "seed = 0\n[limits]\nmax_steps = 0", "limits.max_steps"),
    ("seed = 0", "seed = 0\n[limits]\nmax_steps = 1999", "grid.duration"),
    ("seed = 0", "seed = 0\n[limits]\nmax_trials = 4", "experiment.trials"),
    ("seed = 0", "seed = 0\n[limits]\nmax_memory_gb = 0.01", "experiment.controllers"),
    ("seed = 0", "seed = 0\n[limits]\nmax_memory_gb = nan", "limits.max_memory_gb"),
    ("seed = 0", "seed = 0\n[limits]\nmax_stepz = 1", "limits.max_stepz"),
]


@pytest.mark.parametrize("old,new,field", CASES, ids=[c[1].split("\n")[-1] for c in CASES])
def test_check_and_run_refuse_alike_naming_the_field(tmp_path, capsys, monkeypatch, old, new,
                                                    field):
    import quadilc.experiments.runner as runner

    def no_flight(*a, **k):
        raise AssertionError("flew a config that should have been refused")

    monkeypatch.setattr(runner, "run_experiment", no_flight)
    f = _variant(tmp_path, old, new)
    checked = _one_line_error(capsys, ["check", str(f)])
    ran = _one_line_error(capsys, ["run", str(f), "--out", str(tmp_path / "out")])
    assert field in checked and checked == ran, (checked, ran)
    assert not (tmp_path / "out").exists()


def test_the_default_limits_admit_every_shipped_config_and_can_be_raised(tmp_path, capsys):
    assert Limits() == Limits(max_steps=1_000_000, max_trials=1000, max_memory_gb=4.0)
    for f in CONFIGS.glob("*.toml"):
        if "base" not in tomllib.loads(f.read_text()):
            parse_config(tomllib.loads(f.read_text()))
    long = _variant(tmp_path, "duration = 20.0", "duration = 20000.0")
    assert "limits.max_steps" in _one_line_error(capsys, ["check", str(long)])
    raised = _variant(tmp_path, "seed = 0", "seed = 0\n[limits]\nmax_steps = 2000000\n"
                      "max_memory_gb = 1000", "raised.toml")
    raised.write_text(raised.read_text().replace("duration = 20.0", "duration = 20000.0")
                      .replace('controllers = ["pid", "mpc", "mpc-ilc", "mpc-ilc-paper", '
                               '"smc-ilc", "robust-ilc"]', 'controllers = ["pid"]'))
    doc = tomllib.loads(raised.read_text())
    assert parse_config(doc).limits.max_steps == 2_000_000


def test_memory_estimate_grows_with_what_drives_it():
    doc = copy.deepcopy(RAW)
    doc["limits"] = {"max_memory_gb": 0.2}
    doc["experiment"]["controllers"] = ["pid"]
    doc["experiment"]["trials"] = 5
    parse_config(doc)  # 2000 steps: a few MB
    doc["grid"]["plant_substeps"] = 2000  # 2000 x 2000 x 96 B = 0.38 GB of stage disturbances
    with pytest.raises(ConfigError, match=r"^grid.plant_substeps: .* 0.2\b"):
        parse_config(doc)
    doc["grid"]["plant_substeps"] = 10
    doc["experiment"]["trials"] = 1000  # 2000 x 1000 x 256 B = 0.5 GB of logs
    with pytest.raises(ConfigError, match=r"^experiment.trials: "):
        parse_config(doc)


@pytest.mark.parametrize("text", ["a = " + "[" * 2000 + "]" * 2000,
                                  "a = " + "{b = " * 500 + "1" + "}" * 500])
def test_deep_nesting_is_one_line(tmp_path, capsys, text):
    f = tmp_path / "deep.toml"
    f.write_text(text + "\n")
    assert "nested too deeply" in _one_line_error(capsys, ["check", str(f)])


def test_deep_documents_from_python_are_refused_by_name():
    doc = copy.deepcopy(RAW)
    node = doc["reference"]
    for _ in range(100):
        node["x"] = {}
        node = node["x"]
    with pytest.raises(ConfigError, match=r"^reference: nested deeper than 32 levels$"):
        parse_config(doc)
    with pytest.raises(ConfigError, match="^config: expected a table"):
        parse_config([1, 2])  # type: ignore[arg-type]


def test_a_config_that_checks_is_one_whose_controllers_are_built(tmp_path, capsys):
    ok = _variant(tmp_path, "control_period = 0.01", "control_period = 0.005")
    ok.write_text(ok.read_text().replace("duration = 20.0", "duration = 2.0"))
    assert main(["check", str(ok)]) == 0
    assert "ok" in capsys.readouterr().out


def _sweep(tmp_path, extra):
    f = tmp_path / "s.toml"
    f.write_text(f'base = "{CONFIGS / "paper.toml"}"\n{extra}\n[factors]\ncontroller = ["pid"]\n')
    return f


@pytest.mark.parametrize("extra,field", [
    ('mode = "random"\nsamples = 1\nsample_seed = "abc"', "sample_seed"),
    ('mode = "random"\nsamples = 1\nsample_seed = -3', "sample_seed"),
    ("threshold = nan", "threshold"),
    ("threshold = inf", "threshold"),
    ("threshold = 0", "threshold"),
])
def test_bad_sweep_settings_are_refused_by_name(tmp_path, capsys, extra, field):
    f = _sweep(tmp_path, extra)
    with pytest.raises(SweepError, match=f"^{field}: "):
        load_sweep(f)
    assert field in _one_line_error(capsys, ["check", str(f)])
    assert field in _one_line_error(capsys, ["sweep", str(f), "--out", str(tmp_path / "o"),
                                             "--sequential"])
    assert not (tmp_path / "o").exists()


def test_sweep_tasks_are_held_to_the_same_limits(tmp_path):
    f = _sweep(tmp_path, "[overrides.grid]\nduration = 1e9")
    with pytest.raises(SweepError, match=r"^task 00000: grid.duration: .*max_steps"):
        load_sweep(f)


@pytest.mark.parametrize("window", ["inf", "nan", "-1", "0", "1e9"])
def test_analyze_window_is_checked(tmp_path, capsys, window):
    f = _variant(tmp_path, "duration = 20.0", "duration = 2.0")
    assert "--window" in _one_line_error(capsys, ["analyze", str(f), "--window", window])


# ---- [experiment] seed seeds every random component that names no seed of its own

GUSTY = {**RAW, "disturbance": {"type": "sum", "parts": [
    {"type": "paper", "gains": [0.01] * 6}, {"type": "dryden", "intensity": 1.0},
    {"type": "scaled", "factor": 0.5, "part": {"type": "dryden", "intensity": 0.5}},
    {"type": "dryden", "intensity": 1.0, "seed": 7}]},
    "noise": {"std": 0.01}}


def _gust(doc, seed):
    d = copy.deepcopy(doc)
    d["experiment"] = {**d["experiment"], "seed": seed}
    cfg = parse_config(d)
    t = np.arange(50) * 0.01
    return cfg, cfg.scenario.disturbance.realize(t, 0), cfg.scenario.noise.sample(50, 0)


def test_experiment_seed_seeds_unseeded_gusts_and_noise():
    cfg0, d0, n0 = _gust(GUSTY, 0)
    _, d0b, n0b = _gust(GUSTY, 0)
    cfg1, d1, n1 = _gust(GUSTY, 1)
    assert np.array_equal(d0, d0b) and np.array_equal(n0, n0b)
    assert not np.allclose(d0, d1) and not np.allclose(n0, n1)
    parts0 = cfg0.raw["disturbance"]["parts"]
    seeds = [parts0[1]["seed"], parts0[2]["part"]["seed"], cfg0.raw["noise"]["seed"]]
    assert len(set(seeds)) == 3  # each random component its own stream
    assert parts0[3]["seed"] == 7 == cfg1.raw["disturbance"]["parts"][3]["seed"]
    assert [parts0[1]["seed"], parts0[2]["part"]["seed"]] != [
        cfg1.raw["disturbance"]["parts"][1]["seed"],
        cfg1.raw["disturbance"]["parts"][2]["part"]["seed"]]
    assert "seed" not in GUSTY["noise"]  # the caller's document is not modified
    again = parse_config(cfg0.raw)  # the filled-in document flies the same
    assert np.array_equal(again.scenario.disturbance.realize(np.arange(50) * 0.01, 0), d0)


def test_configs_with_explicit_seeds_ignore_the_experiment_seed():
    doc = tomllib.loads((CONFIGS / "realistic.toml").read_text())
    a, b = copy.deepcopy(doc), copy.deepcopy(doc)
    b["experiment"] = {**b.get("experiment", {}), "seed": 5}
    t = np.arange(50) * 0.01
    assert np.array_equal(parse_config(a).scenario.disturbance.realize(t, 0),
                          parse_config(b).scenario.disturbance.realize(t, 0))


def test_finite_check_names_nested_keys():
    doc = copy.deepcopy(RAW)
    doc["disturbance"]["gains"][2] = math.inf
    with pytest.raises(ConfigError, match=r"gains\[2\]: must be finite"):
        parse_config(doc)


def test_reproduce_iterations_are_held_to_the_limits(tmp_path, capsys):
    err = _one_line_error(capsys, ["reproduce", "--iterations", "5000", "--out",
                                   str(tmp_path / "o")])
    assert "--iterations" in err and "limits.max_trials" in err, err
    assert not (tmp_path / "o").exists()


def test_an_empty_out_is_refused_not_read_as_no_output(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", str(CONFIGS / "circle.toml"), "--out", ""])
    assert exc.value.code == 2
    assert "--out: expected a directory path" in capsys.readouterr().err


def test_a_reader_that_closes_early_ends_the_run_quietly(tmp_path):
    """``quadilc run ... | head``: no error line, the pipe's own exit status."""
    import subprocess
    import sys

    cfg = tmp_path / "short.toml"
    cfg.write_text(PAPER.replace("trials = 5", "trials = 1")
                   .replace('controllers = ["pid", "mpc", "mpc-ilc", "mpc-ilc-paper", "smc-ilc", '
                            '"robust-ilc"]', 'controllers = ["pid"]'))
    run = subprocess.run(["bash", "-o", "pipefail", "-c",
                          f"{sys.executable} -m quadilc run {cfg} | head -c 0"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 141, run.stderr
    assert "error" not in run.stderr, run.stderr
