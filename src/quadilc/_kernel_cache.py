"""Where numba keeps quadilc's compiled kernels, keyed by the kernels' own source.

numba's default cache sits beside each source file and is invalidated only when *that* file
changes; a kernel that inlines a function from another file keeps running the stale callee
after the callee is edited. quadilc's kernels call across files (the closed-loop period
calls the plant, the controllers and the QP solver), so the cache directory is named by a
hash of every source file that imports numba (the files that define kernels): any change to
any kernel compiles afresh, and nothing stale is ever loaded. A file that only mentions numba
(a comment in the runner) is not one of them, so editing it recompiles nothing. Set before
any kernel is defined (``quadilc/__init__``).

The directory is ``$NUMBA_CACHE_DIR/quadilc-<hash>`` when the user set ``NUMBA_CACHE_DIR``,
else ``$XDG_CACHE_HOME/quadilc/numba/<hash>`` (``~/.cache/...``).
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_IMPORTS_NUMBA = re.compile(rb"^\s*(import|from) numba\b", re.MULTILINE)


def _source_hash() -> str:
    h = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        text = path.read_bytes()
        if _IMPORTS_NUMBA.search(text):
            h.update(path.relative_to(_PACKAGE).as_posix().encode())
            h.update(text)
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The directory holding this source tree's compiled kernels."""
    digest = _source_hash()
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user) / f"quadilc-{digest}"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "quadilc" / "numba" / digest


def configure() -> Path:
    """Point numba's cache at :func:`cache_dir` (before any kernel is decorated)."""
    import numba

    path = cache_dir()
    numba.config.CACHE_DIR = str(path)  # type: ignore[attr-defined]
    return path


def _marker(key: str, path: Path | None) -> Path:
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    return (cache_dir() if path is None else path) / f"warm-{digest}"


def is_warm(key: str, path: Path | None = None) -> bool:
    """True when a command has already compiled the kernel set ``key`` for this source tree.

    Any cached kernel is not enough: a run that compiles others (another plant, a learning
    controller) would sit still for minutes without a word.
    """
    return _marker(key, path).is_file()


def mark_warm(key: str, path: Path | None = None) -> None:
    """Record that the kernel set ``key`` is compiled (after a command flew it)."""
    marker = _marker(key, path)
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.touch()
