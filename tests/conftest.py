"""Hypothesis profiles: developers explore new examples every run; CI replays a fixed set.

``.ci/run`` sets ``HYPOTHESIS_PROFILE=ci``, so a landing is judged on the same examples each
time (a new example found locally is kept as an ``@example`` where it taught something).
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


def pytest_configure(config):  # type: ignore[no-untyped-def]
    # flights of minutes (RotorPy's Python plant); deselect them with -m "not slow"
    config.addinivalue_line("markers", "slow: a test of minutes (RotorPy flights)")
