"""The public face: everything a user needs from ``import quadilc``, and the README example."""

import numpy as np

import quadilc


def test_the_public_names_resolve_to_the_real_objects():
    from quadilc.experiments.registry import make_controller
    from quadilc.references import Lemniscate
    from quadilc.sim.runner import run_trial

    assert quadilc.make_controller is make_controller
    assert quadilc.Lemniscate is Lemniscate
    assert quadilc.run_trial is run_trial
    for name in quadilc.__all__:
        assert getattr(quadilc, name) is not None, name
    assert set(dir(quadilc)) == set(quadilc.__all__)


def test_an_unknown_name_is_an_attribute_error():
    try:
        quadilc.NotAThing  # noqa: B018
    except AttributeError as exc:
        assert "NotAThing" in str(exc)
    else:
        raise AssertionError("expected AttributeError")


def test_the_readme_loop_learns_through_the_top_level_names():
    params = quadilc.QuadrotorParams.paper()
    ref = quadilc.Lemniscate()
    ctl = quadilc.make_controller("mpc-ilc", ref, params, duration=2.0)
    scenario = quadilc.Scenario(params, ref, grid=quadilc.TimeGrid(duration=2.0))
    rmse = [quadilc.run_trial(scenario, ctl, trial=j).rmse_3d() for j in range(3)]
    assert isinstance(ctl, quadilc.Controller)
    assert rmse[2] < 0.5 * rmse[0] and np.all(np.isfinite(rmse))


def test_all_lists_exactly_the_lazy_names():
    assert set(quadilc.__all__) == set(quadilc._PUBLIC) | {"KERNEL_CACHE", "__version__"}
