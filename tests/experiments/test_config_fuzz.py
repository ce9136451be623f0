"""Every numeric field of configs/paper.toml set to NaN, inf or a string is refused by name."""

import copy
import math
import tomllib
from pathlib import Path

import pytest

from quadilc.cli import main
from quadilc.experiments.config import ConfigError, parse_config

PAPER = Path(__file__).resolve().parents[2] / "configs" / "paper.toml"
RAW = tomllib.loads(PAPER.read_text())


def _numeric_paths(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _numeric_paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numeric_paths(v, (*path, i))
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield path


PATHS = list(_numeric_paths(RAW))


def _set(doc, path, value):
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _key(path):
    return next(p for p in reversed(path) if isinstance(p, str))


def test_the_paper_config_has_numeric_fields_to_fuzz():
    assert len(PATHS) >= 10
    parse_config(RAW)  # and it is valid as shipped


@pytest.mark.parametrize("path", PATHS, ids=lambda p: ".".join(map(str, p)))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "x"])
def test_bad_value_is_refused_naming_the_key(path, bad):
    doc = copy.deepcopy(RAW)
    _set(doc, path, bad)
    with pytest.raises(ConfigError) as info:
        parse_config(doc)
    msg = str(info.value)
    assert _key(path) in msg and "\n" not in msg


def test_through_the_cli(tmp_path, capsys):
    bad = PAPER.read_text().replace("duration = 20.0", "duration = nan")
    f = tmp_path / "bad.toml"
    f.write_text(bad)
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "duration" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
