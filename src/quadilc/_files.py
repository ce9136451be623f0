"""Writing a file whole or not at all."""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` in one rename (the new file's mode follows the umask);
    on any failure nothing is left behind."""
    write_atomic_with(path, lambda fh: fh.write(text.encode()))


def write_atomic_with(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """Replace ``path`` by what ``write`` writes to a binary file, in one rename; the new
    file's mode follows the umask (not ``mkstemp``'s 0600); on any failure nothing is left
    behind."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
