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

import copy
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "pins"))
import pin_configs  # noqa: E402

PINS = pin_configs.load()


def check(stem, got, pins, here):
    """``got`` (pin_configs.fly of config ``stem``) against ``pins`` as seen from machine kind
    ``here``: bit for bit against its own kind's pins, else the feedback trial to 1e-6 and
    the statuses against every kind's. Returns the trials compared."""
    compared = 0
    for kind, by_config in ([(here, pins[here])] if here in pins else pins.items()):
        want = by_config[stem]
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
                compared += 1
    return compared


@pytest.mark.parametrize("config", pin_configs.shipped(), ids=lambda p: p.stem)
def test_shipped_config_flies_to_its_pins(config):
    got = pin_configs.fly(config, pin_configs.TRIALS)
    # every trial flown was compared with a pin (none skipped, and some flown)
    assert check(config.stem, got, PINS, pin_configs.machine()) >= sum(map(len, got.values())) > 0


def test_off_a_pinned_kind_the_feedback_trial_is_still_checked():
    """The branch another machine kind runs (CI may be one): the feedback trial passes
    against every kind pinned, and a feedback figure moved by 1e-5 is caught."""
    config = next(p for p in pin_configs.shipped() if p.stem == "circle")
    got = pin_configs.fly(config, pin_configs.TRIALS)
    check("circle", got, PINS, "a machine kind never pinned")
    moved = copy.deepcopy(got)
    for rows in moved.values():
        rows[0]["rmse"] = [v * (1 + 1e-5) for v in rows[0]["rmse"]]
    with pytest.raises(AssertionError):
        check("circle", moved, PINS, "a machine kind never pinned")


def test_the_pins_cover_a_machine_kind_and_every_shipped_config():
    assert PINS
    for pins in PINS.values():
        assert set(pins) == {p.stem for p in pin_configs.shipped()}
