"""Every shipped scenario still flies to its pinned figures (tests/pins/pin_configs.py).

On the machine kind the pins were taken on the check is bit for bit (a digest of the logged
states and inputs); elsewhere BLAS kernels may round differently (different CPU flags pick
different OpenBLAS kernels), and a learning update amplifies a last-bit difference to about
1e-8 relative by the third trial, so RMSEs must agree to 1e-6 there: far below any change of
behaviour.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "pins"))
import pin_configs  # noqa: E402

PINS = json.loads(pin_configs.PINS.read_text())


@pytest.mark.parametrize("config", pin_configs.shipped(), ids=lambda p: p.stem)
def test_shipped_config_flies_to_its_pins(config):
    want = PINS[config.stem]
    got = pin_configs.fly(config, pin_configs.TRIALS)
    assert set(got) == set(want)
    same_machine = PINS["machine"] == pin_configs.machine()
    rtol = 1e-9 if same_machine else 1e-6
    for name, rows in got.items():
        for j, row in enumerate(rows):
            pin = want[name][j]
            assert row["status"] == pin["status"], (name, j)
            np.testing.assert_allclose(row["rmse"], pin["rmse"], rtol=rtol, err_msg=f"{name} {j}")
            if same_machine:
                assert row["digest"] == pin["digest"], (name, j)
