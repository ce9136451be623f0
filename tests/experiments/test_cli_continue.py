"""A later run continues learning from the memory a results directory saved; --review."""

import json

import numpy as np

from quadilc.cli import main

SCENARIO = """
name = "short"
[vehicle]
preset = "paper"
[reference]
type = "lemniscate"
[disturbance]
type = "paper"
gains = [0.027, 0.027, 0.027, 0.0019, 0.0019, 0.00011]
[grid]
duration = 2.0
[experiment]
trials = 2
controllers = ["mpc", "mpc-ilc"]
"""


def rmse(directory):
    summary = json.loads((directory / "summary.json").read_text())
    return [(t["iteration"], t["rmse_3d"]) for t in summary["controllers"]["mpc-ilc"]["trials"]]


def test_a_later_run_continues_where_the_saved_memory_stopped(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SCENARIO)
    assert main(["run", str(cfg), "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "memory" / "mpc-ilc.npz").is_file()
    capsys.readouterr()
    assert main(["run", str(cfg), "--out", str(tmp_path / "b"), "--continue",
                 str(tmp_path / "a")]) == 0
    # the progress lines number a continued learner's trials on from its memory's
    err = capsys.readouterr().err
    assert "mpc-ilc trial 3/4:" in err and "mpc-ilc trial 4/4:" in err
    assert "mpc trial 1/2:" in err and "trial 3/2" not in err
    # the same four trials flown at once
    four = SCENARIO.replace("trials = 2", "trials = 4")
    cfg4 = tmp_path / "s4.toml"
    cfg4.write_text(four)
    assert main(["run", str(cfg4), "--out", str(tmp_path / "c")]) == 0
    continued = rmse(tmp_path / "a") + rmse(tmp_path / "b")
    assert [i for i, _ in continued] == [1, 2, 3, 4]
    np.testing.assert_array_equal([r for _, r in continued], [r for _, r in rmse(tmp_path / "c")])


def test_continue_refuses_a_directory_without_the_memory_in_one_line(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SCENARIO)
    (tmp_path / "empty").mkdir()
    assert main(["run", str(cfg), "--continue", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("quadilc: error: --continue:") and len(err.splitlines()) == 1


def test_continue_refuses_a_memory_of_another_flight(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SCENARIO)
    assert main(["run", str(cfg), "--out", str(tmp_path / "a")]) == 0
    other = tmp_path / "o.toml"
    other.write_text(SCENARIO.replace('type = "lemniscate"', 'type = "circle"'))
    capsys.readouterr()
    assert main(["run", str(other), "--continue", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert "learned with" in err and len(err.splitlines()) == 1


def test_continue_refuses_a_directory_flown_under_another_disturbance(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SCENARIO)
    assert main(["run", str(cfg), "--out", str(tmp_path / "a")]) == 0
    capsys.readouterr()
    # the memory's own provenance (controller, model, reference, grid) is the same here
    stronger = tmp_path / "d.toml"
    stronger.write_text(SCENARIO.replace("gains = [0.027,", "gains = [0.054,"))
    assert main(["run", str(stronger), "--out", str(tmp_path / "b"), "--continue",
                 str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "disturbance.gains" in err and "0.054" in err
    assert not (tmp_path / "b").exists()
    # the flight's name, trials and safety bounds are not the flight: continued
    renamed = tmp_path / "r.toml"
    renamed.write_text(SCENARIO.replace('name = "short"', 'name = "longer"')
                       .replace("trials = 2", "trials = 1")
                       + "[bounds]\nmax_position_error = 3.0\n")
    assert main(["run", str(renamed), "--out", str(tmp_path / "c"), "--continue",
                 str(tmp_path / "a")]) == 0
    # the flight is read from the directory as quadilc wrote it: an edited summary is refused
    summary = tmp_path / "a" / "summary.json"
    summary.write_text(summary.read_text().replace('"short"', '"edited"'))
    capsys.readouterr()
    assert main(["run", str(cfg), "--continue", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "changed since quadilc wrote it" in err, err
