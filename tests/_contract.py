"""Test helpers shared across test directories (``tests/`` is on the path: its conftest)."""


class ThroughTheContract:
    """Hides a compiled controller's kernel: run_trial must fly it period by period
    through ``compute`` (the Python path)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.control_period = inner.control_period

    def begin_trial(self):
        self.inner.begin_trial()

    def compute(self, t, state):
        return self.inner.compute(t, state)

    def end_trial(self):
        self.inner.end_trial()

    @property
    def diagnostics(self):
        return self.inner.diagnostics
