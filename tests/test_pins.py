"""Every shipped scenario still flies to its pinned figures (tests/pins/pin_configs.py).

On a machine kind pinned the check is bit for bit (a digest of the logged states and inputs).
Elsewhere the compiled kernels and BLAS round differently (other CPU flags pick other
instructions and OpenBLAS kernels): the feedback's trial then agrees to 1e-9 relative, but a
learning update's discrete decisions (a Gauss-Newton step accepted or halved, a kept
linearization reused or not, an active set at a kink) can turn on a last bit. Between the two
machine kinds pinned, the first learning trial of ``mismatch-lighter`` differs by 9x
(docs/testing.md, "Pins"). So on a machine kind not pinned, the feedback's trial and every
trial's status are checked against each pinned kind, and the learning trials are not.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "pins"))
import pin_configs  # noqa: E402

PINS = pin_configs.load()


@pytest.mark.parametrize("config", pin_configs.shipped(), ids=lambda p: p.stem)
def test_shipped_config_flies_to_its_pins(config):
    here = pin_configs.machine()
    got = pin_configs.fly(config, pin_configs.TRIALS)
    for kind, pins in ([(here, PINS[here])] if here in PINS else PINS.items()):
        want = pins[config.stem]
        assert set(got) == set(want), kind
        for name, rows in got.items():
            for j, row in enumerate(rows):
                pin = want[name][j]
                assert row["status"] == pin["status"], (kind, name, j)
                if kind == here:
                    assert row["digest"] == pin["digest"], (name, j)
                elif j == 0:
                    np.testing.assert_allclose(row["rmse"], pin["rmse"], rtol=1e-6,
                                               err_msg=f"{kind} {name} {j}")


def test_the_pins_cover_a_machine_kind_and_every_shipped_config():
    assert PINS
    for pins in PINS.values():
        assert set(pins) == {p.stem for p in pin_configs.shipped()}
