"""Gaussian measurement noise on the 12-state.

The measured state is ``[x y z phi theta psi xdot ydot zdot phidot thetadot psidot]`` in m, rad,
m/s and rad/s (positions and velocities in the world frame, Euler angles and their rates).
``MeasurementNoise.sample(n, trial)`` gives white, zero-mean, independent Gaussian noise to add to
``n`` consecutive measurements; seeding follows :mod:`quadilc.disturbances.base`.
"""

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from quadilc.disturbances.base import (
    N_STATES,
    FloatArray,
    as_flag,
    as_seed,
    as_trial,
    as_vector,
    make_rng,
)

__all__ = ["MeasurementNoise"]


def _as_count(n: object) -> int:
    if isinstance(n, bool | np.bool_) or not isinstance(n, int | np.integer) or int(n) < 0:
        raise ValueError(f"n: expected a non-negative integer, got {n!r}")
    return int(n)


@dataclass(frozen=True)
class MeasurementNoise:
    """White Gaussian noise on the measured 12-state.

    Attributes:
        std: standard deviation per state, a scalar (broadcast) or 12 values >= 0, in the state's
            units (m, rad, m/s, rad/s); stored as a 12-tuple. A zero entry leaves that state
            noise-free.
        seed: non-negative integer; the generator is ``default_rng([seed, trial])``, or
            ``default_rng(seed)`` when ``repeat`` (same noise sequence in every trial).
        repeat: if True every trial sees the same noise sequence.
    """

    std: npt.ArrayLike
    seed: int
    repeat: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "std", as_vector("std", self.std, N_STATES, allow_scalar=True, nonnegative=True)
        )
        object.__setattr__(self, "seed", as_seed("seed", self.seed))
        object.__setattr__(self, "repeat", as_flag("repeat", self.repeat))

    def sample(self, n: int, trial: int = 0) -> FloatArray:
        """Noise for ``n`` measurements of trial ``trial``: shape (n, 12), float64.

        Row ``k`` is the noise on the ``k``-th measurement; rows are drawn in order, so the
        first rows of a longer sample equal a shorter one.
        """
        count = _as_count(n)
        k = as_trial(trial)
        normals = make_rng(self.seed, k, self.repeat).standard_normal((count, N_STATES))
        return normals * np.asarray(self.std, dtype=np.float64)[None, :]
