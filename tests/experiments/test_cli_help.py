"""What a newcomer meets on the command line: accurate help with examples, --version, progress
that shows through a pipe, a notice while kernels compile, one line on Ctrl-C (issue 17)."""

import re
import shlex

import pytest

import quadilc
from quadilc import cli
from quadilc.cli import build_parser, main

COMMANDS = {"reproduce", "run", "check", "plot", "report", "analyze", "sweep", "bench",
            "replay", "review", "compile"}


def _help(capsys, argv):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0
    return capsys.readouterr().out


def test_top_level_help_lists_every_command_plainly(capsys):
    out = _help(capsys, ["--help"])
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) == COMMANDS
    for name in COMMANDS:
        assert f"\n    {name} " in out, name
    assert "``" not in out and "examples:" in out


@pytest.mark.parametrize("name", sorted(COMMANDS - {"bench"}))
def test_every_command_has_a_working_example(capsys, name):
    out = _help(capsys, [name, "--help"])
    assert "example:\n  quadilc " in out
    example = out.split("example:\n  quadilc ", 1)[1].splitlines()[0]
    args = build_parser().parse_args(shlex.split(example))  # the example parses
    assert args.command == name
    assert "``" not in out


def test_positional_arguments_are_documented(capsys):
    assert re.search(r"SCENARIO\.toml\s+scenario file", _help(capsys, ["run", "--help"]))
    assert "--out DIR" in _help(capsys, ["run", "--help"])
    assert "scenario file, or a sweep file" in _help(capsys, ["check", "--help"])


def test_bench_help_is_the_benchmark_runners_own(capsys):
    out = _help(capsys, ["bench", "--help"])
    assert out.startswith("usage: quadilc bench") and "rest" not in out
    assert "sim" in out and "--json" in out


def test_version(capsys):
    assert _help(capsys, ["--version"]).strip() == f"quadilc {quadilc.__version__}"


@pytest.fixture
def small(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text("[reference]\ntype = 'circle'\n[grid]\nduration = 1.0\n"
                 "[experiment]\ntrials = 2\ncontrollers = ['pid', 'mpc']\n")
    return f


def test_one_progress_line_per_trial_through_a_pipe(small, capsys, monkeypatch):
    import quadilc._kernel_cache as kc

    monkeypatch.setattr(kc, "is_warm", lambda key, path=None: True)
    assert main(["run", str(small)]) == 0
    err = capsys.readouterr().err.splitlines()
    lines = [e.split(":")[0] for e in err]
    # the controllers fly side by side: each one's trials in order, whichever lands first
    for name in ("pid", "mpc"):
        assert [e for e in lines if e.startswith(name)] == [f"{name} trial 1/2",
                                                            f"{name} trial 2/2"], lines
    assert len(lines) == 4, lines
    assert all(" mm (completed)" in e and "RMSE " in e for e in err)


def test_a_trial_that_did_not_complete_says_so_in_its_line(tmp_path, capsys):
    f = tmp_path / "d.toml"
    f.write_text("[reference]\ntype = 'circle'\n[grid]\nduration = 1.0\n"
                 "[disturbance]\ntype = 'constant'\nvalue = [1.0, 0, 0, 0, 0, 0]\n"
                 "[bounds]\nmax_position_error = 0.01\n"
                 "[experiment]\ntrials = 1\ncontrollers = ['pid']\n")
    assert main(["run", str(f)]) == 0
    out, err = capsys.readouterr()
    line = next(e for e in err.splitlines() if e.startswith("pid trial 1/1"))
    assert "over the first" in line and "(diverged at t=" in line
    assert "diverged at" in out and ")d" in out  # and the table marks it


def test_compile_notice_only_on_a_cold_cache(small, capsys, monkeypatch):
    import quadilc._kernel_cache as kc

    monkeypatch.setattr(kc, "is_warm", lambda key, path=None: False)
    assert main(["run", str(small)]) == 0
    first = capsys.readouterr().err.splitlines()[0]
    feedback = cli.compile_estimate(False)
    assert first == (f"quadilc: compiling kernels (first run, about {feedback}); "
                     "later runs reuse them")
    small.write_text(small.read_text().replace("'mpc'", "'mpc-ilc'"))
    assert main(["run", str(small)]) == 0
    learning = cli.compile_estimate(True)
    assert f"about {learning})" in capsys.readouterr().err.splitlines()[0]
    assert learning != feedback  # a learning controller compiles more, and is told so
    monkeypatch.setattr(kc, "is_warm", lambda key, path=None: True)
    assert main(["run", str(small)]) == 0
    assert "compiling" not in capsys.readouterr().err


def test_each_set_of_kernels_is_announced_until_a_command_has_flown_it(small, capsys,
                                                                       monkeypatch, tmp_path):
    import quadilc._kernel_cache as kc

    monkeypatch.setattr(kc, "cache_dir", lambda: tmp_path / "kernels")
    assert main(["run", str(small)]) == 0
    assert "compiling kernels" in capsys.readouterr().err  # nothing marked yet
    assert main(["run", str(small)]) == 0
    assert "compiling" not in capsys.readouterr().err
    small.write_text(small.read_text().replace("'mpc'", "'mpc-ilc'"))  # other kernels
    assert main(["run", str(small)]) == 0
    assert "compiling kernels" in capsys.readouterr().err


def test_a_terminal_gets_the_bar_not_lines(small, capsys, monkeypatch):
    import sys

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert main(["run", str(small)]) == 0
    assert "trial 1/2:" not in capsys.readouterr().err


def test_ctrl_c_is_one_line_and_leaves_nothing(small, tmp_path, capsys, monkeypatch):
    import quadilc.experiments.runner as runner

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_experiment", interrupted)
    assert main(["run", str(small), "--out", str(tmp_path / "o" / "deep")]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "quadilc: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.toml"]


def test_compiling_ahead_leaves_reproduce_nothing_to_announce(capsys, monkeypatch, tmp_path):
    """The install step's ``quadilc compile`` marks the kernel set the paper experiment flies,
    so the Quickstart's first ``reproduce`` runs warm and silent (README, Quickstart)."""
    import quadilc._kernel_cache as kc
    import quadilc.experiments.runner as runner

    monkeypatch.setattr(kc, "cache_dir", lambda: tmp_path / "kernels")
    flown = []
    monkeypatch.setattr(runner, "run_experiment", lambda cfg, **kw: flown.append(cfg))
    paper = cli.load_config(cli.DEFAULT_CONFIG)
    cli._compile_notice(paper)
    assert "compiling kernels" in capsys.readouterr().err  # cold: reproduce would say so
    assert main(["compile"]) == 0
    (ahead,) = flown
    assert ahead.controllers == paper.controllers and ahead.trials >= 2  # learning updates too
    capsys.readouterr()
    cli._compile_notice(paper)
    assert capsys.readouterr().err == ""
