"""How much of a trial's error repeats, from what the last learning step predicted for it.

A learning step removes what it learns of the last trial's error, repeating or not, so the
part that does not repeat (sensor noise through the loop, gusts, a scattered start, a
disturbance whose phase moves between trials) is learned too and comes back in the next
trial as an error of its own. Write a trial's error as ``e_j = c_j + n_j``: ``c`` what a
feedforward can remove (it repeats), ``n`` what it cannot (independent from trial to trial,
Σ‖n‖² ≈ ν on average). A step that removes the fraction α of the learnable error leaves

    E Σ‖e_{j+1}‖² = (1 − α)² C + α² ν + ν,        C = Σ‖c_j‖²,

lowest at α* = C / (C + ν), the Wiener (or scalar Kalman) fraction; a full step doubles ν.
Both are read from two trials. The step's prediction for trial j, made from trial j − 1,
carries n_{j−1} forward as if it repeated, so the miss ``e_j − ê_j`` is ``n_j − n_{j−1}``
plus what the prediction got wrong: Σ‖miss‖² / 2 estimates ν (from above: a prediction's
own error counts as non-repeating, which only makes the step more cautious). Then
``C = Σ‖e_j‖² − ν`` and ``α* = 1 − ν / Σ‖e_j‖²`` (0 when the error is all noise: nothing
is learned until it is not).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Repeatability:
    """The split of one trial's error into what repeats and what does not.

    Attributes:
        total: Σ‖e_j‖² over the trial's instants, m².
        nonrepeating: the estimate ν of Σ‖n_j‖², m² (half the squared miss of the
            prediction made for this trial).
        samples: instants summed (N + 1).
    """

    total: float
    nonrepeating: float
    samples: int

    @property
    def step_fraction(self) -> float:
        """α* = C / (C + ν) in [0, 1]: the fraction of a learnable error worth removing."""
        if self.total <= 0.0:
            return 1.0
        return float(min(1.0, max(0.0, 1.0 - self.nonrepeating / self.total)))

    @property
    def repeating_rms(self) -> float:
        """3-D RMS of the repeating part, m (√(C / samples))."""
        return float(np.sqrt(max(self.total - self.nonrepeating, 0.0) / self.samples))

    @property
    def nonrepeating_rms(self) -> float:
        """3-D RMS of the non-repeating part, m (√(ν / samples))."""
        return float(np.sqrt(self.nonrepeating / self.samples))


def split(error: np.ndarray, predicted: np.ndarray) -> Repeatability:
    """The trial's ``error`` (N + 1, 3), m, against the ``predicted`` one (same shape).

    Raises ValueError when the shapes differ or either is not finite (a prediction that
    failed is not a measurement of the noise).
    """
    if error.shape != predicted.shape:
        raise ValueError(f"predicted: shape {predicted.shape} differs from the error's "
                         f"{error.shape}")
    if not (np.all(np.isfinite(error)) and np.all(np.isfinite(predicted))):
        raise ValueError("predicted: the error or its prediction is not finite")
    miss = error - predicted
    return Repeatability(float(np.sum(error ** 2)), 0.5 * float(np.sum(miss ** 2)),
                         int(error.shape[0]))
