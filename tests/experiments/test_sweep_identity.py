"""A sweep store belongs to one sweep: its factors and its base scenario, as they were."""

from pathlib import Path

import pytest

from quadilc.experiments.sweep import SweepError, SweepStore, load_sweep

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SWEEP = """
name = "same-name"
base = "base.toml"
[factors]
controller = ["mpc"]
seed = [0, 1]
trials = [2]
[overrides.grid]
duration = {duration}
"""


def _sweep(tmp_path, *, base_text=None, duration="1.0", name="sweep.toml"):
    (tmp_path / "base.toml").write_text(base_text or (CONFIGS / "paper.toml").read_text())
    p = tmp_path / name
    p.write_text(SWEEP.format(duration=duration))
    return load_sweep(p)


def test_the_same_sweep_reopens_its_store(tmp_path):
    a = _sweep(tmp_path)
    SweepStore(tmp_path / "out", a)
    b = _sweep(tmp_path)
    assert b.digest == a.digest
    SweepStore(tmp_path / "out", b)  # resumes


@pytest.mark.parametrize("change", ["base grid", "base disturbance", "overrides"])
def test_a_sweep_whose_base_scenario_differs_is_refused_by_the_store(tmp_path, change):
    paper = (CONFIGS / "paper.toml").read_text()
    a = _sweep(tmp_path)
    SweepStore(tmp_path / "out", a)
    if change == "base grid":
        assert "plant_substeps = 10" in paper
        b = _sweep(tmp_path, base_text=paper.replace("plant_substeps = 10",
                                                     "plant_substeps = 20"))
    elif change == "base disturbance":
        old = "gains = [0.027, 0.027, 0.027,"
        assert old in paper
        b = _sweep(tmp_path, base_text=paper.replace(old, "gains = [0.02, 0.027, 0.027,"))
    else:
        b = _sweep(tmp_path, duration="1.5")
    # the factors and the task list are the same; only the scenario under them changed
    assert [t.task_id for t in b.tasks] == [t.task_id for t in a.tasks]
    assert b.tasks == a.tasks
    assert b.digest != a.digest
    with pytest.raises(SweepError, match="different sweep"):
        SweepStore(tmp_path / "out", b)


def test_a_random_sweep_takes_any_non_negative_sample_seed(tmp_path):
    (tmp_path / "base.toml").write_text((CONFIGS / "paper.toml").read_text())
    sweep = tmp_path / "rnd.toml"

    def spec(sample_seed):
        sweep.write_text(SWEEP.format(duration="1.0").replace(
            "[factors]", f"mode = \"random\"\nsamples = 2\nsample_seed = {sample_seed}\n"
            "[factors]").replace("seed = [0, 1]", "seed = [0, 1, 2, 3, 4, 5]"))
        return load_sweep(sweep)

    picks = {s: [t.seed for t in spec(s).tasks] for s in (0, 1, 7)}
    assert all(len(p) == 2 for p in picks.values())
    assert len({tuple(p) for p in picks.values()}) > 1  # the seed chooses the sample
    assert picks[7] == [t.seed for t in spec(7).tasks]  # and the same seed, the same one
    with pytest.raises(SweepError, match="sample_seed"):
        spec(-1)


def test_a_task_row_reports_the_last_trial_s_rmse_per_axis(tmp_path):
    from quadilc.experiments.sweep import run_task, task_config

    spec = _sweep(tmp_path, duration="1.0")
    task = spec.tasks[0]
    row = run_task(spec.base, task, spec.threshold)
    from quadilc.experiments.runner import run_experiment

    last = run_experiment(task_config(spec.base, task)).runs[task.controller].trials[-1]
    assert [row["rmse_x"], row["rmse_y"], row["rmse_z"]] == pytest.approx(list(last.rmse()))
    assert row["rmse_3d_last"] == pytest.approx(last.rmse_3d())
    assert len({row["rmse_x"], row["rmse_y"], row["rmse_z"]}) == 3
