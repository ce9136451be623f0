"""Replay saved trials with the plant alone, to show a log holds what the plant saw.

A results directory keeps, per trial, the commands the controller issued and its trial index;
its ``summary.json`` keeps the scenario document, with every seed. From those the plant's
whole input is rebuilt (the disturbance at every RK4 stage and the faults from their specs
and seeds, the trial's initial state and variation, the latency's effective times, an
autopilot's loop), and the plant is flown again through the same compiled period
(:func:`quadilc.sim.loop.actuate_period`) with the logged commands: no controller, no
measurement. The replayed states must equal the logged ones; :func:`replay` gives the
largest deviation per trial.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadilc.experiments.config import parse_config
from quadilc.results import ExperimentResult
from quadilc.sim import loop
from quadilc.sim.external import ExternalPlant
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import Scenario, prepare


@dataclass(frozen=True)
class Replayed:
    """One trial replayed: the largest deviation of the replayed from the logged states.

    Attributes:
        controller: its name; trial: its index (0-based).
        position: largest |Δ position| over the trial, m.
        state: largest |Δ| over all 12 states (m, rad, m/s, rad/s).
        periods: control periods replayed.
    """

    controller: str
    trial: int
    position: float
    state: float
    periods: int


def replay_states(scenario: Scenario, trial: TrialResult) -> np.ndarray:
    """The 12-states (K + 1, 12) the plant flies under ``trial``'s logged commands."""
    prep = prepare(scenario, trial.trial)
    commands = np.ascontiguousarray(trial.inputs, dtype=float)
    k_flown = commands.shape[0]
    log = prep.new_log(0)
    plant = scenario.params
    if isinstance(plant, ExternalPlant):
        s, data = prep.data.substeps, prep.data
        plant.reset(prep.state0, prep.actuator0)  # as the runner starts it
        for k in range(k_flown):
            plant.advance(commands[k], data.disturbance[2 * k * s: 2 * (k + 1) * s + 1],
                          data.plant_dt, s)
            log.states[k + 1] = plant.plant.state12()
    else:
        st = prep.new_state()
        for k in range(k_flown):
            loop.actuate_period(k, prep.data, st, commands[k], log)
    return log.states[:k_flown + 1]


def replay(result: ExperimentResult) -> list[Replayed]:
    """Replay every logged trial of ``result`` (from :func:`quadilc.report.store.load_results`)."""
    scenario = parse_config(result.raw_config, result.name).scenario
    out = []
    for name, run in result.runs.items():
        for t in run.trials:
            states = replay_states(scenario, t)
            d = np.abs(states - t.states[:states.shape[0]])
            out.append(Replayed(name, t.trial, float(d[:, :3].max()), float(d.max()),
                                t.inputs.shape[0]))
    return out


def replay_directory(directory: str | Path) -> list[Replayed]:
    """:func:`replay` of a results directory."""
    from quadilc.report.store import load_results

    return replay(load_results(directory))
