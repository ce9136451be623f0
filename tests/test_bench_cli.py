"""``quadilc bench`` runs the benchmarks of a source checkout, and says so when there are none."""

from pathlib import Path

from quadilc import cli


def test_bench_without_a_benchmarks_directory_says_so_in_one_line(tmp_path, monkeypatch, capsys):
    fake = tmp_path / "site-packages" / "quadilc" / "cli.py"  # as in a wheel install
    monkeypatch.setattr(cli, "__file__", str(fake))
    assert cli.main(["bench", "sim"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("quadilc: error: bench:") and "\n" not in err


def test_bench_names_every_benchmark_of_the_checkout():
    root = Path(cli.__file__).resolve().parents[2] / "benchmarks"
    names = {p.stem for p in root.glob("bench_*.py")}
    assert names == {"bench_sim", "bench_mpc", "bench_step", "bench_learning", "bench_batch"}
    parser = cli.bench_parser()
    for which in ("sim", "mpc", "step", "learning", "batch", "all"):
        assert parser.parse_args([which]).which == which


def test_the_first_run_of_a_benchmark_says_it_is_compiling(tmp_path, monkeypatch, capsys):
    import sys
    import types

    root = Path(cli.__file__).resolve().parents[2] / "benchmarks"
    monkeypatch.syspath_prepend(str(root))
    import run_all

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # a source tree never run here
    fake = types.SimpleNamespace(main=lambda argv: 0)
    monkeypatch.setattr(run_all.importlib, "import_module", lambda name: fake)
    assert run_all.run("sim", []) == 0
    assert "compiling kernels" in capsys.readouterr().err
    assert run_all.run("sim", []) == 0  # warm now: silent
    assert capsys.readouterr().err == ""
    monkeypatch.delitem(sys.modules, "run_all")


def test_a_json_path_that_cannot_be_written_is_refused_before_any_figure(tmp_path, capsys):
    """Checked at parse time: the benchmark never starts (it would take minutes), and the
    user's file is untouched."""
    import pytest

    mine = tmp_path / "mine.json"
    mine.write_text('{"mine": 1}')
    afile = tmp_path / "afile"
    afile.write_text("")
    for argv, message in ((["bench", "sim", "--json", str(mine)], "exists; not overwriting"),
                          (["bench", "sim", "--json", str(tmp_path / "no" / "x.json")],
                           "is not a directory"),
                          (["bench", "all", "--json", str(afile)], "is a file")):
        with pytest.raises(SystemExit) as exc:
            cli.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert message in err and "--json" in err, err
    assert mine.read_text() == '{"mine": 1}'
