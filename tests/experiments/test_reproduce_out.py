"""`quadilc reproduce` checks --out before it does any work, and leaves nothing behind."""

import os

from quadilc import cli
from quadilc.experiments.config import ConfigError


def test_a_bad_out_is_refused_before_the_config_is_loaded(tmp_path, monkeypatch, capsys):
    def no_work(*a, **k):
        raise AssertionError("loaded the config before checking --out")

    monkeypatch.setattr(cli, "load_config", no_work)
    (tmp_path / "mine.txt").write_text("a file of yours")
    assert cli.main(["reproduce", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "mine.txt" in err[0]
    assert os.listdir(tmp_path) == ["mine.txt"]


def test_a_config_that_fails_after_the_check_leaves_no_staging(tmp_path, monkeypatch, capsys):
    def bad(*a, **k):
        raise ConfigError("grid.duration: must be positive")

    monkeypatch.setattr(cli, "load_config", bad)
    assert cli.main(["reproduce", "--out", str(tmp_path / "new" / "out")]) == 2
    assert "grid.duration" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []  # no staging directory, no parent made for it
