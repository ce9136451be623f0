from dataclasses import replace

import numpy as np
import pytest

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning.controller import LearningController
from quadilc.learning.identification import VehicleEstimate
from quadilc.learning.start import StartSettings
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle, Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial
from quadilc.sim.sensing import TrialVariation

P = QuadrotorParams.paper()
SC = Scenario(P, Lemniscate(), PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 3),
              TimeGrid(2.0, 0.01, 10))


def learner(name="mpc-ilc", ref=None, model=P):
    return make_controller(name, ref or SC.reference, model, duration=2.0)


@pytest.mark.parametrize("name", ["mpc-ilc", "mpc-ilc-kf", "robust-ilc", "mpc-ilc-paper"])
def test_a_saved_memory_continues_learning_exactly(tmp_path, name):
    straight = learner(name)
    for j in range(4):
        last = run_trial(SC, straight, j)
    first = learner(name)
    for j in range(2):
        run_trial(SC, first, j)
    first.save(tmp_path / "m.npz")
    later = learner(name)  # a new process, as it were
    prov = later.load(tmp_path / "m.npz")
    assert prov["controller"] == name and prov["steps"] == 200
    for j in range(2, 4):
        resumed = run_trial(SC, later, j)
    assert np.array_equal(resumed.states, last.states)
    assert np.array_equal(later.feedforward, straight.feedforward)


@pytest.mark.parametrize("other,field", [
    (lambda: learner(ref=Circle()), "reference"),
    (lambda: learner("smc-ilc"), "controller"),
    (lambda: learner(model=P.scaled(mass=1.1)), r"model\.mass"),  # the field, not the repr
    (lambda: make_controller("mpc-ilc", SC.reference, P, duration=3.0), "steps"),
])
def test_loading_into_another_flight_is_refused_in_one_line(tmp_path, other, field):
    ctl = learner()
    run_trial(SC, ctl, 0)
    ctl.save(tmp_path / "m.npz")
    with pytest.raises(ValueError, match=f"learned with {field} = ") as exc:
        other().load(tmp_path / "m.npz")
    assert "\n" not in str(exc.value)


def test_a_users_file_is_never_overwritten(tmp_path):
    ctl = learner()
    run_trial(SC, ctl, 0)
    theirs = tmp_path / "thesis.npz"
    theirs.write_bytes(b"not ours")
    with pytest.raises(FileExistsError):
        ctl.save(theirs)
    with pytest.raises(FileExistsError, match="not a quadilc"):
        ctl.save(theirs, overwrite=True)
    assert theirs.read_bytes() == b"not ours"
    ours = ctl.save(tmp_path / "m.npz")
    ctl.save(ours, overwrite=True)  # its own file may be replaced
    with pytest.raises(ValueError, match="not a quadilc"):
        learner().load(theirs)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_the_monitors_state_crosses_the_file(tmp_path):
    """What the safety monitor decides the next trial by is saved: the loop a rejected trial
    flew (a retry on another loop gives the gain back) and a trial it excused (the next
    one over the bound rolls back whatever the rehearsal predicts)."""
    ctl = learner()
    run_trial(SC, ctl, 0)
    ctl._excused = True
    ctl._rejected_model = P.scaled(mass=1.05)
    ctl.save(tmp_path / "m.npz")
    later = learner()
    later.load(tmp_path / "m.npz")
    assert later._excused is True
    assert later._rejected_model == ctl._rejected_model
    ctl._excused, ctl._rejected_model = False, None
    ctl.save(tmp_path / "n.npz")
    later.load(tmp_path / "n.npz")
    assert later._excused is False and later._rejected_model is None


def test_a_start_corrected_learner_continues_exactly(tmp_path):
    """The mean start and the model a start is corrected by cross the file
    (learning/start.py): without them the resumed trial would fly uncorrected."""
    sc = replace(SC, initial="trim", variation=TrialVariation(initial_scatter=0.01, seed=3))

    def corrected():
        ctl = learner()
        ctl.start = StartSettings()
        return ctl

    straight = corrected()
    for j in range(4):
        last = run_trial(sc, straight, j)
    first = corrected()
    for j in range(2):
        run_trial(sc, first, j)
    first.save(tmp_path / "m.npz")
    later = corrected()
    later.load(tmp_path / "m.npz")
    assert later._starts == 2 and later._start_model is not None
    for j in range(2, 4):
        resumed = run_trial(sc, later, j)
    assert np.any(later._correction)
    assert np.array_equal(resumed.states, last.states)


def test_a_saved_memory_has_the_mode_the_umask_gives(tmp_path):
    import os
    import stat

    ctl = learner()
    run_trial(SC, ctl, 0)
    old = os.umask(0o027)
    try:
        path = ctl.save(tmp_path / "m.npz")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640


@pytest.mark.parametrize("damage", ["truncated", "no feedforward", "wrong shape"])
def test_a_damaged_memory_is_refused_in_one_line_and_loads_nothing(tmp_path, damage):
    ctl = learner()
    run_trial(SC, ctl, 0)
    path = ctl.save(tmp_path / "m.npz")
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:1000])
    else:
        data = dict(np.load(path))
        if damage == "no feedforward":
            del data["feedforward"]
        else:
            data["feedforward"] = data["feedforward"][:-1]
        np.savez(path, **data)
    fresh = learner()
    with pytest.raises(ValueError, match="^memory: ") as exc:
        fresh.load(path)
    assert "\n" not in str(exc.value)
    assert np.all(fresh.feedforward == 0.0) and fresh.memory.model is None


def test_an_existing_memory_is_replaced_only_when_asked(tmp_path):
    """Saving over a memory already there, even one of quadilc's own, is refused unless
    ``overwrite=True`` is passed (through the controller and through
    :func:`quadilc.learning.memory.save` alike), and the refused save leaves the file as
    it was."""
    from quadilc.learning import memory

    ctl = learner()
    run_trial(SC, ctl, 0)
    path = ctl.save(tmp_path / "m.npz")
    before = path.read_bytes()
    run_trial(SC, ctl, 1)  # a memory that differs from the one on disk
    for save in (ctl.save, lambda p: memory.save(ctl, p)):
        with pytest.raises(FileExistsError, match="overwrite=True"):
            save(path)
        assert path.read_bytes() == before
    ctl.save(path, overwrite=True)
    assert path.read_bytes() != before


def test_the_identified_vehicle_crosses_the_file(tmp_path):
    """The vehicle identified last is saved whole: its mass, every inertia (the yaw one
    too, which a rehearsal flies), the mass's standard error (the drift follower's floor),
    the fit's residual and its sample count come back as they were."""
    ctl = learner()
    run_trial(SC, ctl, 0)
    # values that differ from each other and from the model's, so a field read from its
    # neighbour's slot shows
    ctl.identified = VehicleEstimate(0.83, (0.041, 0.043, 0.079), 0.0042, 0.12, 150)
    ctl.save(tmp_path / "m.npz")
    later = learner()
    later.load(tmp_path / "m.npz")
    got = later.identified
    assert got is not None
    assert (got.mass, got.inertia, got.mass_std, got.residual, got.samples) == (
        0.83, (0.041, 0.043, 0.079), 0.0042, 0.12, 150)


def test_a_memory_learned_by_another_law_names_both_laws(tmp_path):
    """Loading into a controller of the same name whose law is of another class is refused
    naming the law and both laws whole (their fields are not comparable one by one)."""
    ctl = learner()
    run_trial(SC, ctl, 0)
    ctl.save(tmp_path / "m.npz")
    fresh = learner()
    other = LearningController(fresh.feedback, learner("mpc-ilc-paper").law, fresh.steps,
                               name=fresh.name)
    with pytest.raises(ValueError, match=r'learned with law = "NormOptimalLaw\(') as exc:
        other.load(tmp_path / "m.npz")
    assert 'this controller has "PaperTanhLaw(' in str(exc.value)
    assert "\n" not in str(exc.value)
