"""Imports run one way (docs/architecture.md): checked on the source, not by convention."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "quadilc"

#: package -> packages it must never import (directly or lazily inside a function)
FORBIDDEN = {
    "plant": ("control", "learning", "sim", "experiments", "report", "cli", "gym"),
    "disturbances": ("control", "learning", "sim", "experiments", "report", "cli", "gym"),
    "references": ("control", "learning", "sim", "experiments", "report", "cli", "gym"),
    "control": ("learning", "sim", "experiments", "report", "cli", "gym"),
    "learning": ("sim", "experiments", "report", "cli", "gym"),
    "sim": ("experiments", "report", "cli", "gym"),
    "report": ("experiments", "cli", "gym"),
    "gym": ("cli",),
}


def imported(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m.split(".")[1] for m in out if m.startswith("quadilc.") and m.count(".") >= 1}


def modules(package: str) -> list[Path]:
    p = SRC / package
    return sorted(p.rglob("*.py")) if p.is_dir() else [SRC / f"{package}.py"]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_a_layer_imports_nothing_above_it(package):
    bad = {str(m.relative_to(SRC)): sorted(imported(m) & set(FORBIDDEN[package]))
           for m in modules(package)}
    assert not {k: v for k, v in bad.items() if v}


def test_the_check_sees_imports():
    assert "experiments" in imported(SRC / "cli.py")


def test_no_function_takes_more_than_ten_parameters():
    """Kernel inputs travel in bundles (named tuples), not long positional lists."""
    long = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                a = node.args
                names = [*a.posonlyargs, *a.args, *a.kwonlyargs]
                count = len(names) + (a.vararg is not None) + (a.kwarg is not None)
                count -= bool(names) and names[0].arg in ("self", "cls")
                if count > 10:
                    long.append(f"{path.relative_to(SRC)}:{node.name} ({count})")
    assert not long, long
