"""Config boundary: build disturbance and noise models from plain dicts (JSON/TOML/YAML specs).

A disturbance spec is a mapping with a ``"type"`` key naming an entry of :data:`DISTURBANCES`
and the dataclass fields as the other keys, e.g.::

    {"type": "paper", "gains": [1, 1, 1, 0, 0, 0]}
    {"type": "sum", "parts": [{"type": "paper"}, {"type": "dryden", "intensity": 1.0, "seed": 3}]}

Errors are ``ValueError`` whose message starts with the dotted path of the offending entry, e.g.
``"disturbance.parts[1].gainz: unknown key; expected one of gains, offset, amplitude, frequency"``.
"""

import dataclasses
from collections.abc import Mapping
from typing import Any

from quadilc.disturbances.base import Disturbance
from quadilc.disturbances.deterministic import (
    Constant,
    PaperDisturbance,
    Scaled,
    Sinusoid,
    Step,
    Sum,
    Zero,
)
from quadilc.disturbances.dryden import DrydenGust
from quadilc.disturbances.noise import MeasurementNoise

__all__ = ["DISTURBANCES", "make_disturbance", "make_measurement_noise"]

DISTURBANCES: dict[str, type] = {
    "paper": PaperDisturbance,
    "constant": Constant,
    "sinusoid": Sinusoid,
    "step": Step,
    "dryden": DrydenGust,
    "zero": Zero,
    "sum": Sum,
    "scaled": Scaled,
}
"""Spec ``"type"`` name -> disturbance class. ``"sum"`` takes ``parts``: a list of specs."""


def _build(cls: type, params: Mapping[str, Any], path: str) -> Any:
    """Instantiate dataclass ``cls`` from ``params`` with path-prefixed key/field errors."""
    fields = [f for f in dataclasses.fields(cls) if f.init]
    names = [f.name for f in fields]
    for key in params:
        if key not in names:
            expected = ", ".join(names) if names else "no keys besides type"
            raise ValueError(f"{path}.{key}: unknown key; expected one of {expected}")
    for f in fields:
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and f.name not in params:
            raise ValueError(f"{path}.{f.name}: missing required key")
    try:
        return cls(**params)
    except ValueError as exc:
        # Field validators start their messages with the field name.
        raise ValueError(f"{path}.{exc}") from None


def _as_mapping(spec: object, path: str) -> Mapping[str, Any]:
    if not isinstance(spec, Mapping):
        raise ValueError(f"{path}: expected a mapping, got {type(spec).__name__}")
    for key in spec:
        if not isinstance(key, str):
            raise ValueError(f"{path}: keys must be strings, got {key!r}")
    return spec


def make_disturbance(spec: Mapping[str, Any], *, path: str = "disturbance") -> Disturbance:
    """Build a disturbance from a spec mapping (see the module docstring).

    Args:
        spec: ``{"type": name, **fields}`` with ``name`` a key of :data:`DISTURBANCES`; for
            ``"sum"``, ``"parts"`` is a list of specs built recursively.
        path: prefix for error messages (the spec's location in the config).

    Raises:
        ValueError: unknown or missing ``type``, unknown or missing keys, invalid values; the
            message starts with the dotted path of the offending key.
    """
    params = dict(_as_mapping(spec, path))
    if "type" not in params:
        raise ValueError(
            f"{path}.type: missing required key; expected one of {', '.join(DISTURBANCES)}"
        )
    kind = params.pop("type")
    if not isinstance(kind, str) or kind not in DISTURBANCES:
        raise ValueError(
            f"{path}.type: unknown disturbance type {kind!r}; "
            f"expected one of {', '.join(DISTURBANCES)}"
        )
    cls = DISTURBANCES[kind]
    if cls is Sum and "parts" in params:
        parts = params["parts"]
        if not isinstance(parts, list | tuple):
            raise ValueError(f"{path}.parts: expected a list of disturbance specs")
        params["parts"] = tuple(
            make_disturbance(part, path=f"{path}.parts[{i}]") for i, part in enumerate(parts)
        )
    if cls is Scaled and "part" in params:
        params["part"] = make_disturbance(params["part"], path=f"{path}.part")
    built: Disturbance = _build(cls, params, path)
    return built


def make_measurement_noise(
    spec: Mapping[str, Any], *, path: str = "measurement_noise"
) -> MeasurementNoise:
    """Build :class:`MeasurementNoise` from ``{"std": ..., "seed": ..., "repeat": ...}``.

    Same error conventions as :func:`make_disturbance`; no ``"type"`` key.
    """
    noise: MeasurementNoise = _build(MeasurementNoise, _as_mapping(spec, path), path)
    return noise
