"""What a disturbance refuses, and how it says so: one line, the field first, the value."""

import numpy as np
import pytest

from quadilc.disturbances import DrydenGust


@pytest.mark.parametrize("gains", [[[1, 2], [3]], "1,2,3,4,5,6", [True] * 6])
def test_bad_gains_are_refused_naming_the_field_and_quoting_the_value(gains):
    from quadilc.disturbances import PaperDisturbance

    with pytest.raises(ValueError) as info:
        PaperDisturbance(gains=gains)
    msg = str(info.value)
    assert msg.startswith("gains: ") and "\n" not in msg, msg
    assert repr(gains) in msg and "..." not in msg  # short values are quoted whole


def test_a_long_bad_value_is_quoted_shortened_to_one_readable_line():
    from quadilc.disturbances import PaperDisturbance

    with pytest.raises(ValueError) as info:
        PaperDisturbance(gains="0.1, " * 40)
    quoted = str(info.value).split("got ", 1)[1]
    assert len(quoted) == 60 and quoted.endswith("...") and quoted.startswith("'0.1, 0.1")


@pytest.mark.parametrize("times", [[1.0, 0.0], [0.0, 0.2, 0.1], [0.0, np.nan]])
def test_a_time_grid_that_goes_back_or_is_not_finite_is_refused(times):
    with pytest.raises(ValueError, match="times"):
        DrydenGust(intensity=1.0, seed=0).realize(np.array(times))


@pytest.mark.parametrize("times", [[0.5], [0.0, 0.0, 0.1]])
def test_a_single_instant_or_a_repeated_instant_is_a_valid_grid(times):
    out = DrydenGust(intensity=1.0, seed=0).realize(np.array(times))
    assert out.shape == (len(times), 6) and np.all(np.isfinite(out))
