"""Sphinx configuration: the API reference from the docstrings, and the notes in docs/*.md.

The API pages are written at build time from :data:`PACKAGES` (one line per package; the
modules inside each are found by walking the package), so a new module appears without
editing anything here, and a moved one cannot leave a stale page behind.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))  # a checkout without an install builds too

import quadilc  # noqa: E402

project = "quadilc"
author = "the quadilc authors"
copyright = "the quadilc authors"  # noqa: A001 (Sphinx's name)
release = version = quadilc.__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "**/.ipynb_checkpoints"]
myst_heading_anchors = 3  # "#the-trial-clock" links within and across pages
myst_enable_extensions = ["dollarmath"]

# The docstrings are Google style ("Args:", "Attributes:", "Returns:"). Attributes become
# fields of their class, not separate entries, so a dataclass's fields are not described
# twice (once by napoleon, once by autodoc).
napoleon_google_docstring = True
napoleon_numpy_docstring = True
napoleon_use_ivar = True
# "Modes:" lists a value and what it does, like "Args:" (references.base.YawSpec)
napoleon_custom_sections = [("Modes", "params_style")]
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True,
                           "member-order": "bysource", "exclude-members": "__init__"}
autodoc_typehints = "description"
autodoc_class_signature = "separated"
autodoc_mock_imports = ["gymnasium", "rotorpy"]  # optional extras

html_theme = "furo"
html_title = f"quadilc {release}"

#: The packages of the API reference, in reading order: (package, title, what it holds).
#: Add a package here and its modules are documented.
PACKAGES: list[tuple[str, str, str]] = [
    ("quadilc.plant", "Plant", "parameters, the equations of motion, mixer and integrators"),
    ("quadilc.disturbances", "Disturbances", "the paper's D(t), turbulence, sensor noise"),
    ("quadilc.references", "References", "trajectories with exact derivatives"),
    ("quadilc.control", "Control", "the controller contract, MPC, PID, sliding mode"),
    ("quadilc.learning", "Learning", "ILC laws, lifted models, convergence analysis"),
    ("quadilc.sim", "Simulation", "running trials: the closed loop, faults, batches"),
    ("quadilc.experiments", "Experiments", "configs, the controller registry, runs, sweeps"),
    ("quadilc.report", "Report", "tables, figures, the HTML page, the results store"),
]
#: The top-level modules (``quadilc.results``, ``quadilc.cli``, ...), found by walking
#: ``quadilc``; a package missing from :data:`PACKAGES` still gets a page of its own.
TOP_MODULES = sorted(f"quadilc.{m.name}" for m in pkgutil.iter_modules(quadilc.__path__)
                     if not m.ispkg and not m.name.startswith("_"))


# ---- docstrings as the code writes them, made safe for docutils -----------------------------
# The docstrings are read in the terminal too, so they write |x| for a norm and indent a
# formula under the sentence that introduces it. Docutils reads |x| as a substitution and an
# indented formula with a deeper continuation line as an error; both are fixed here rather
# than in every docstring: a bar outside ``literals`` is escaped, and an indented block that
# follows a plain sentence becomes a literal block (it is always a formula or code).

_DEBUG = bool(os.environ.get("QUADILC_DOCS_DEBUG"))
_LITERAL = re.compile(r"(``.*?``)")
_MARKUP = re.compile(r"^\s*(\.\.|:|[-*+] |\d+[.)] |>>>|[=+-]{3,})")


def _escape_bars(line: str) -> str:
    parts = _LITERAL.split(line)
    return "".join(p if p.startswith("``") else p.replace("|", "\\|") for p in parts)


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def safe_docstring(lines: list[str]) -> list[str]:
    """``lines`` of a docstring (after napoleon) with bars escaped and formula blocks made
    literal; see the comment above."""
    out = [_escape_bars(line) for line in lines]
    i = 0
    while i < len(out) - 2:
        head, blank, block = out[i], out[i + 1], out[i + 2]
        if (head.strip() and not blank.strip() and block.strip()
                and _indent(block) > _indent(head) and not _MARKUP.match(head)
                and not head.rstrip().endswith("::") and not _MARKUP.match(block)):
            j = i + 2
            while j < len(out) and (not out[j].strip() or _indent(out[j]) > _indent(head)):
                j += 1
            body = out[i + 2:j]
            out[i + 2:j] = [line.replace("\\|", "|") for line in body]  # literal: as written
            text = head.rstrip()
            out[i] = text + ":" if text.endswith(":") else text + " ::"
            if _DEBUG:
                print("literal block after:", text, file=sys.stderr)
            i = j
        else:
            i += 1
    return out


def _process_docstring(app, what, name, obj, options, lines):  # type: ignore[no-untyped-def]
    if _DEBUG:
        print("docstring of", name, file=sys.stderr)
    lines[:] = safe_docstring(lines)


def setup(app):  # type: ignore[no-untyped-def]
    # after napoleon (priority 500) has turned "Args:" and friends into fields
    app.connect("autodoc-process-docstring", _process_docstring, priority=600)


def _modules(package: str) -> list[str]:
    """The package and its public modules, found by walking it (private ones skipped)."""
    pkg = importlib.import_module(package)
    found = [package]
    for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{package}."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            found.append(info.name)
    return found


def _title(text: str, rule: str = "=") -> str:
    return f"{text}\n{rule * len(text)}\n"


def _automodule(name: str) -> str:
    return f".. automodule:: {name}\n\n"


def _public_face() -> str:
    """The names ``quadilc`` exports (its ``__all__``), linked to where they are described."""
    names = list(getattr(quadilc, "__all__", []))
    # the package's docstring only: its names are described where they are defined
    lines = [_title("The quadilc package"), ".. automodule:: quadilc\n   :no-members:\n\n"]
    if names:
        lines.append("Exported by ``import quadilc``:\n\n")
        for n in names:
            obj = getattr(quadilc, n)
            module = getattr(obj, "__module__", None)
            qual = getattr(obj, "__qualname__", None)
            doc = (getattr(obj, "__doc__", None) or "").strip().split("\n")[0]
            summary = f": {_escape_bars(doc)}" if module and qual and doc else ""
            if module and qual and module != "quadilc":
                lines.append(f"- :py:obj:`{n} <{module}.{qual}>`{summary}\n")
            else:
                lines.append(f"- ``{n}``\n")
    return "".join(lines)


def write_api_pages(out: Path = HERE / "api" / "generated") -> None:
    """Write one page per package of :data:`PACKAGES` (and the top-level pages) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    pages = {"quadilc": _public_face()}
    listed = {p for p, _, _ in PACKAGES}
    # a package nobody has listed yet still gets its page, titled by its name
    extra = [(f"quadilc.{m.name}", m.name, "not yet described in docs/conf.py")
             for m in pkgutil.iter_modules(quadilc.__path__)
             if m.ispkg and not m.name.startswith("_") and f"quadilc.{m.name}" not in listed]
    for package, title, blurb in PACKAGES + extra:
        text = [_title(f"{title}: ``{package}``"), f"{blurb[0].upper()}{blurb[1:]}.\n\n"]
        for i, name in enumerate(_modules(package)):
            if i:
                text.append(_title(f"``{name}``", "-"))
            text.append(_automodule(name))
        pages[package] = "".join(text)
    text = [_title("Results, command line and integrations")]
    for name in TOP_MODULES:
        text += [_title(f"``{name}``", "-"), _automodule(name)]
    pages["quadilc.toplevel"] = "".join(text)
    index = [_title("API reference"),
             "Generated from the docstrings. Units, frames and shapes are in each entry.\n\n",
             ".. toctree::\n   :maxdepth: 2\n\n"]
    index += [f"   {name}\n" for name in pages]
    pages["index"] = "".join(index)
    for name, body in pages.items():
        path = out / f"{name}.rst"
        if not path.exists() or path.read_text() != body:  # unchanged pages stay cached
            path.write_text(body)


write_api_pages()
