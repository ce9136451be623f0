"""The ``slow`` marker: flights of several minutes (RotorPy's Python plant); deselect them
with ``-m "not slow"``."""


def pytest_configure(config):  # type: ignore[no-untyped-def]
    config.addinivalue_line("markers", "slow: a test of minutes (RotorPy flights)")
