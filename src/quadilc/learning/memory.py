"""Learning that persists: a learning controller's memory saved to a file and loaded back.

The file (NumPy ``.npz``) holds everything that crosses trials (the learned feedforward,
the trial the safety monitor compares with and its feedforward, the monitor's gain scale,
the trial count, the last record a law compares with, the law's own memory: its lifted
model, a cross-trial filter's estimate and a trust-region step's state; the vehicle
identified last and the drift the feedback follows; the disturbance profile that defines
the common clock, the offsets of the trials learned on it and a split memory's second
part; the error the last step predicted for the next trial, which splits it into what
repeats and what does not, the RMSE and the feedback model of a trial a rollback rejected,
and whether the monitor excused the last trial over its bound) and its provenance:
the quadilc version, the controller and law, the reference, control period and trial length, the
controller's model of the vehicle, and a fingerprint of the reference tables and model.
Loading into a controller whose fingerprint differs is refused with one line saying what
differs, so learning is never continued on another flight. A file is written whole or not
at all, and an existing file that is not a quadilc memory is never overwritten.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from quadilc._files import write_atomic_with
from quadilc.learning.identification import VehicleEstimate
from quadilc.learning.laws import LawMemory, StepState, TrialEstimate, TrialRecord
from quadilc.learning.lifted import LTVModel

if TYPE_CHECKING:
    from quadilc.learning.controller import LearningController

FORMAT = "quadilc-learning-memory/1"


def provenance(ctl: LearningController) -> dict[str, Any]:
    """What a memory was learned on (JSON-serializable)."""
    from quadilc import __version__

    fb = ctl.feedback
    h = hashlib.sha256()
    for table in getattr(ctl, "nominal_tables", fb.tables):
        h.update(np.ascontiguousarray(table[:ctl.steps]).tobytes())
    nominal = getattr(ctl, "nominal_model", fb.model)
    h.update(repr(nominal).encode())
    h.update(repr(ctl.law).encode())
    return {"format": FORMAT, "quadilc": __version__, "controller": ctl.name,
            "feedback": fb.name, "law": repr(ctl.law), "reference": repr(fb.reference),
            "control_period": fb.control_period, "steps": ctl.steps,
            "model": repr(nominal), "fingerprint": h.hexdigest()}


def _fields(text: str) -> dict[str, str] | None:
    """``Name(a=1, b=(2, 3))`` as {"a": "1", "b": "(2, 3)"}; None for anything else."""
    head, _, body = text.partition("(")
    if not head.isidentifier() or not body.endswith(")"):
        return None
    out, depth, start = {}, 0, 0
    body = body[:-1]
    for i, ch in enumerate(body + ","):
        depth += ch in "([{"
        depth -= ch in ")]}"
        if ch == "," and depth == 0:
            name, eq, value = body[start:i].strip().partition("=")
            if not eq:
                return None
            out[name] = value
            start = i + 1
    return out


def _first_difference(key: str, theirs: object, ours: object) -> tuple[str, str, str]:
    """The first field of a dataclass repr (``model``, ``law``) that differs, so a refusal
    names ``model.max_rotor_thrust`` rather than two whole reprs."""
    if isinstance(theirs, str) and isinstance(ours, str):
        a, b = _fields(theirs), _fields(ours)
        if a is not None and b is not None and theirs.partition("(")[0] == ours.partition("(")[0]:
            for name in [*a, *(n for n in b if n not in a)]:
                if a.get(name) != b.get(name):
                    return f"{key}.{name}", str(a.get(name)), str(b.get(name))
    return key, repr(theirs), repr(ours)


def _is_memory(path: Path) -> bool:
    try:
        with np.load(path, allow_pickle=False) as data:
            return json.loads(str(data["provenance"]))["format"] == FORMAT
    except (OSError, ValueError, KeyError):
        return False


def save(ctl: LearningController, path: str | Path, overwrite: bool = False) -> Path:
    """Write ``ctl``'s memory to ``path`` atomically; refuses to replace a foreign file."""
    dest = Path(path)
    if dest.exists():
        if not overwrite:
            raise FileExistsError(f"memory: {dest} exists; pass overwrite=True to replace it")
        if not dest.is_file() or not _is_memory(dest):
            raise FileExistsError(f"memory: {dest} is not a quadilc learning memory; "
                                  "refusing to overwrite it")
    arrays: dict[str, Any] = {"provenance": np.array(json.dumps(provenance(ctl))),
                              "feedforward": ctl.feedforward,
                              "scalars": np.array([ctl._gain_scale, ctl._trial]),
                              "retried": np.array(ctl._retried),
                              # the rejected trial's RMSE (m) a retry is compared with
                              "rejected": np.array(ctl._rejected),
                              # the last trial over the bound was kept, the rehearsal having
                              # excused it (the next one over the bound rolls back)
                              "excused": np.array(ctl._excused),
                              "feedback_model": np.array([ctl.feedback.model.mass,
                                                          ctl.feedback.model.Ix,
                                                          ctl.feedback.model.Iy])}
    if ctl._rejected_model is not None:  # the loop the rejected trial flew (mass, Ix, Iy)
        rm = ctl._rejected_model
        arrays["rejected_model"] = np.array([rm.mass, rm.Ix, rm.Iy])
    # the drift the feedback follows (its factor on the mass, the last fitted masses)
    fits = np.array(getattr(ctl, "_fits", ()), dtype=float).reshape(-1)
    arrays["drift"] = np.array([getattr(ctl, "_drift", 1.0), *fits])
    # the starts flown (their count and mean: the start the memory learns for) and the model
    # the next trial's start is corrected by (learning/start.py)
    arrays["start"] = np.array([ctl._starts, *ctl._start_mean])
    if ctl._start_model is not None:
        arrays["start_model_a"] = ctl._start_model.a
        arrays["start_model_b"] = ctl._start_model.b
    profile = getattr(ctl, "_profile", None)
    if profile is not None:  # the disturbance's common clock (learning/clock.py)
        arrays["clock_profile"] = profile
        arrays["clock_offsets"] = np.array([ctl._profiled, *ctl._offsets], dtype=float)
    if np.any(ctl.slope) or np.any(ctl._best_slope):  # the split memory's part C
        arrays["clock_slope"] = ctl.slope
        arrays["best_clock_slope"] = ctl._best_slope
    if ctl._expected is not None:  # the error the last step predicted for the next trial
        arrays["expected_error"] = ctl._expected
    if ctl._best is not None:
        arrays["best_rmse"] = np.array(ctl._best[0])
        arrays["best_feedforward"] = ctl._best[1]
        if ctl._best_error is not None:
            arrays["best_error"] = ctl._best_error
    prev = ctl._previous
    if prev is not None:
        for name in ("states", "controller_states", "feedforward", "error", "error_rate",
                     "commands"):
            arrays[f"previous_{name}"] = getattr(prev, name)
    mem = ctl.memory
    if mem.model is not None:
        arrays["model_a"], arrays["model_b"] = mem.model.a, mem.model.b
    if mem.estimate is not None:
        est = mem.estimate
        arrays["estimate_error"] = est.error
        arrays["estimate_change"] = est.predicted_change
        arrays["estimate_scalars"] = np.array([est.variance, est.gain])
    if mem.step is not None:
        arrays["step_state"] = np.array([mem.step.gain, mem.step.before, mem.step.predicted])
    ident = ctl.identified
    if ident is not None:
        arrays["identified"] = np.array([ident.mass, *ident.inertia, ident.mass_std,
                                         ident.residual, ident.samples])
    dest.parent.mkdir(parents=True, exist_ok=True)
    # uncompressed, as the logs: deflating the lifted model's float64 blocks halves the file
    # for ~0.4 s of CPU per memory, on reproduce's critical path
    write_atomic_with(dest, lambda fh: np.savez(fh, **arrays))
    return dest


def load(ctl: LearningController, path: str | Path) -> dict[str, Any]:
    """Load a memory saved by :func:`save` into ``ctl``; its provenance is returned.

    Raises:
        ValueError: the file is not a quadilc memory, or was learned on another flight (the
            message names the first field that differs).
    """
    src = Path(path)
    try:
        data = dict(np.load(src, allow_pickle=False))
        prov = json.loads(str(data["provenance"]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"memory: {src} is not a quadilc learning memory ({exc})") from None
    if not isinstance(prov, dict):
        raise ValueError(f"memory: {src} is not a quadilc learning memory (no provenance)")
    if prov.get("format") != FORMAT:
        raise ValueError(f"memory: {src} has format {prov.get('format')!r}, expected {FORMAT}")
    here = provenance(ctl)
    for key in ("controller", "law", "reference", "control_period", "steps", "model",
                "fingerprint"):
        if prov.get(key) != here[key]:
            field, theirs, ours = _first_difference(key, prov.get(key), here[key])
            raise ValueError(f"memory: {src} was learned with {field} = {theirs}; this "
                             f"controller has {ours}")
    # checked whole before anything is loaded: a damaged file leaves the controller as it was
    missing = [key for key in ("feedforward", "scalars") if key not in data]
    if missing:
        raise ValueError(f"memory: {src} is damaged: no {missing[0]}")
    if np.shape(data["feedforward"]) != ctl.feedforward.shape:
        raise ValueError(f"memory: {src} is damaged: feedforward has shape "
                         f"{np.shape(data['feedforward'])}, expected {ctl.feedforward.shape}")
    ctl.feedforward = np.array(data["feedforward"], dtype=float)
    if "feedback_model" in data:
        mass, ix, iy = (float(v) for v in data["feedback_model"])
        fbm = ctl.feedback.model
        if (mass, ix, iy) != (fbm.mass, fbm.Ix, fbm.Iy):
            ctl.set_feedback_model(replace(fbm, mass=mass, Ix=ix, Iy=iy))
    if "drift" in data:
        ctl._drift = float(data["drift"][0])
        fits = [float(v) for v in data["drift"][1:]]
        ctl._fits = tuple(zip(fits[::2], fits[1::2], strict=True))
    ctl._starts, ctl._start_mean = 0, np.zeros(12)
    if "start" in data:
        ctl._starts = int(data["start"][0])
        ctl._start_mean = np.array(data["start"][1:], dtype=float)
    ctl._start_model = (LTVModel(data["start_model_a"], data["start_model_b"])
                        if "start_model_a" in data else None)
    ctl._profile, ctl._profiled, ctl._offsets = None, 0, []
    if "clock_profile" in data:
        ctl._profile = np.array(data["clock_profile"], dtype=float)
        ctl._profiled = int(data["clock_offsets"][0])
        ctl._offsets = [float(v) for v in data["clock_offsets"][1:]]
    ctl.slope = (np.array(data["clock_slope"], dtype=float) if "clock_slope" in data
                 else np.zeros_like(ctl.feedforward))
    ctl._best_slope = (np.array(data["best_clock_slope"], dtype=float)
                       if "best_clock_slope" in data else np.zeros_like(ctl.feedforward))
    ctl._gain_scale = float(data["scalars"][0])
    ctl._trial = int(data["scalars"][1])
    ctl._retried = bool(data["retried"]) if "retried" in data else False
    ctl._rejected = float(data["rejected"]) if "rejected" in data else math.inf
    ctl._excused = bool(data["excused"]) if "excused" in data else False
    ctl._rejected_model = None
    if "rejected_model" in data:
        mass, ix, iy = (float(v) for v in data["rejected_model"])
        ctl._rejected_model = replace(ctl.feedback.model, mass=mass, Ix=ix, Iy=iy)
    ctl._expected = (np.array(data["expected_error"], dtype=float)
                     if "expected_error" in data else None)
    ctl._best = ((float(data["best_rmse"]), np.array(data["best_feedforward"]))
                 if "best_rmse" in data else None)
    ctl._best_error = (np.array(data["best_error"], dtype=float)
                       if ctl._best is not None and "best_error" in data else None)
    ctl._previous = None
    if "previous_states" in data:
        ctl._previous = TrialRecord(
            states=data["previous_states"], controller_states=data["previous_controller_states"],
            feedforward=data["previous_feedforward"], error=data["previous_error"],
            error_rate=data["previous_error_rate"], control_period=ctl.control_period,
            commands=data["previous_commands"])
    model = LTVModel(data["model_a"], data["model_b"]) if "model_a" in data else None
    estimate = None
    if "estimate_error" in data:
        var, gain = data["estimate_scalars"]
        estimate = TrialEstimate(data["estimate_error"], float(var), data["estimate_change"],
                                 float(gain))
    step = StepState(*(float(v) for v in data["step_state"])) if "step_state" in data else None
    ctl.memory = LawMemory(model, estimate, step)
    ctl.identified = None
    if "identified" in data:
        v = [float(x) for x in data["identified"]]
        ctl.identified = VehicleEstimate(v[0], (v[1], v[2], v[3]), v[4], v[5], int(v[6]))
    return prov
