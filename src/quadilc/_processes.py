"""Whether work can be handed to forked processes here (the runner's workers, the figures'
renderers)."""

from __future__ import annotations

import multiprocessing


def can_fork() -> bool:
    """The fork start method exists and this process may have children (a daemonic
    process, such as a pool's worker, may not)."""
    return ("fork" in multiprocessing.get_all_start_methods()
            and not multiprocessing.current_process().daemon)
