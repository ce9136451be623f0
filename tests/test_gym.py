import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from quadilc.experiments.registry import make_controller  # noqa: E402
from quadilc.gym import QuadrotorTrackingEnv  # noqa: E402
from quadilc.plant.params import QuadrotorParams  # noqa: E402
from quadilc.references import Circle  # noqa: E402
from quadilc.sim.grid import TimeGrid  # noqa: E402
from quadilc.sim.runner import Scenario, run_trial  # noqa: E402


def _scenario():
    from quadilc.disturbances import DrydenGust

    return Scenario(params=QuadrotorParams.paper(), reference=Circle(),
                    disturbance=DrydenGust(intensity=1.0, seed=2), grid=TimeGrid(2.0, 0.01, 10))


def test_passes_the_gymnasium_checker():
    check_env(QuadrotorTrackingEnv(_scenario()), skip_render_check=True)


def test_an_episode_flown_by_a_quadilc_controller_matches_run_trial():
    sc = _scenario()
    env = QuadrotorTrackingEnv(sc)
    obs, info = env.reset(seed=5)
    ctl = make_controller("mpc", sc.reference, sc.params, duration=2.0)
    ctl.begin_trial()
    states, total = [obs], 0.0
    for k in range(sc.grid.steps):
        obs, reward, terminated, truncated, _ = env.step(ctl.compute(k * 0.01, obs))
        states.append(obs)
        total += reward
        assert not terminated
    assert truncated
    expected = run_trial(sc, make_controller("mpc", sc.reference, sc.params, duration=2.0),
                         trial=info["trial"])
    assert np.array_equal(np.array(states), expected.states)
    assert total == pytest.approx(-np.sum(expected.position_error[1:] ** 2))


def test_reset_with_a_seed_reproduces_the_episode():
    env = QuadrotorTrackingEnv(_scenario())
    a = env.reset(seed=1)[1]["trial"]
    assert env.reset(seed=1)[1]["trial"] == a and env.reset(seed=2)[1]["trial"] != a
