"""Trajectory references with exact (jet-based) derivatives up to snap.

A reference maps time (s) to the quadrotor's flat outputs: position (m, world frame, z up) with
velocity, acceleration, jerk and snap, and yaw (rad) with its rate and acceleration, as a
:class:`FlatOutput`. Build one directly (``Lemniscate()``) or by name from a config::

    ref = make_reference("circle", radius=2.0, yaw="tangent")
    out = ref.evaluate(np.linspace(0.0, ref.period, 500))
    out.derivatives.shape  # (5, 500, 3)
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from .base import FlatOutput, JetReference, Reference, YawSpec
from .trajectories import Circle, FigureEight, Helix, Hover, Lemniscate, Step

__all__ = [
    "REFERENCES",
    "Circle",
    "FigureEight",
    "FlatOutput",
    "Helix",
    "Hover",
    "JetReference",
    "Lemniscate",
    "Reference",
    "Step",
    "YawSpec",
    "make_reference",
]

#: Registry name -> reference class (each class's ``name`` attribute is its key).
REFERENCES: dict[str, type[JetReference]] = {
    cls.name: cls for cls in (Lemniscate, Circle, FigureEight, Helix, Hover, Step)
}


def make_reference(name: str, **params: Any) -> Reference:
    """Construct the reference registered under ``name`` with keyword parameters.

    Raises:
        ValueError: ``"reference: unknown name ..."`` for an unregistered name,
            ``"reference.<param>: unknown parameter ..."`` for a parameter the class does not
            have, and the class's own ``"<field>: ..."`` errors for invalid values.
    """
    try:
        cls = REFERENCES[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"reference: unknown name {name!r}; choose from {', '.join(sorted(REFERENCES))}"
        ) from None
    # Every registered class is a dataclass; JetReference itself is not, hence the ignore.
    expected = sorted(f.name for f in fields(cls))  # type: ignore[arg-type]
    unknown = sorted(set(params) - set(expected))
    if unknown:
        raise ValueError(
            f"reference.{unknown[0]}: unknown parameter for {name!r}; "
            f"expected one of {', '.join(expected)}"
        )
    return cls(**params)
