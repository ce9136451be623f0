"""Tests for quadilc.disturbances: values, seeding, Dryden statistics, validation, registry."""

import dataclasses
import math

import numpy as np
import pytest

from quadilc.disturbances import (
    DISTURBANCES,
    N_CHANNELS,
    Constant,
    Disturbance,
    DrydenGust,
    MeasurementNoise,
    PaperDisturbance,
    Sinusoid,
    Step,
    Sum,
    Zero,
    make_disturbance,
    make_measurement_noise,
)

GAINS = (1.0, 2.0, 0.5, 0.0, -1.0, 3.0)
T = np.linspace(0.0, 2.0, 401)  # uniform grid, dt = 5 ms


def gust(**kwargs: object) -> DrydenGust:
    params: dict[str, object] = {"intensity": 1.5, "seed": 7}
    params.update(kwargs)
    return DrydenGust(**params)  # type: ignore[arg-type]


def lag1(x: np.ndarray) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-1], x[1:]) / np.dot(x, x))


# --------------------------------------------------------------------------- deterministic models


def test_paper_values_at_known_times() -> None:
    d = PaperDisturbance(gains=GAINS).realize(np.array([0.0, 0.25, 0.5, 0.75]))
    g = np.array(GAINS)
    np.testing.assert_allclose(d[0], 10.0 * g, atol=1e-12)
    np.testing.assert_allclose(d[1], 30.0 * g, atol=1e-12)
    np.testing.assert_allclose(d[2], 10.0 * g, atol=1e-12)
    np.testing.assert_allclose(d[3], -10.0 * g, atol=1e-12)


def test_paper_defaults_are_the_paper_disturbance_on_every_channel() -> None:
    d = PaperDisturbance().realize(T, trial=5)
    expected = 10.0 + 20.0 * np.sin(2.0 * np.pi * T)
    assert d.shape == (T.size, N_CHANNELS) and d.dtype == np.float64
    np.testing.assert_allclose(d, np.repeat(expected[:, None], 6, axis=1), atol=1e-12)
    # Deterministic: trial is ignored.
    np.testing.assert_array_equal(d, PaperDisturbance().realize(T, trial=0))


def test_paper_custom_offset_amplitude_frequency() -> None:
    d = PaperDisturbance(offset=1.0, amplitude=2.0, frequency=2.0).realize([0.125])
    np.testing.assert_allclose(d, np.full((1, 6), 3.0), atol=1e-12)  # sin(2 pi 2 0.125) = 1


@pytest.mark.parametrize(
    "model",
    [
        PaperDisturbance(),
        Constant(GAINS),
        Sinusoid(amplitude=GAINS, frequency=1.0),
        Step(time=0.5, value=GAINS),
        Zero(),
        Sum((Zero(), Constant(GAINS))),
        DrydenGust(1.0, seed=1),
    ],
)
def test_shapes_dtype_and_protocol(model: Disturbance) -> None:
    assert isinstance(model, Disturbance)
    d = model.realize(T)
    assert d.shape == (T.size, 6) and d.dtype == np.float64
    assert model.realize(np.array([])).shape == (0, 6)
    assert model.realize(np.array([0.0, 0.0, 1.0])).shape == (3, 6)  # repeated times


def test_constant_zero_sinusoid_step_values() -> None:
    np.testing.assert_array_equal(Constant(GAINS).realize(T), np.tile(GAINS, (T.size, 1)))
    np.testing.assert_array_equal(Zero().realize(T), np.zeros((T.size, 6)))

    amp = np.arange(1.0, 7.0)
    phase = np.array([0.0, np.pi / 2, np.pi, 0.0, 0.0, -np.pi / 2])
    s = Sinusoid(amplitude=amp, frequency=0.5, phase=phase, offset=np.full(6, 2.0))
    np.testing.assert_allclose(s.realize([0.0])[0], 2.0 + amp * np.sin(phase), atol=1e-12)
    np.testing.assert_allclose(s.realize([0.5])[0], 2.0 + amp * np.sin(np.pi / 2 + phase))
    scalar = Sinusoid(amplitude=amp, frequency=0.5, phase=np.pi / 2)
    assert scalar.phase == (np.pi / 2,) * 6
    np.testing.assert_allclose(scalar.realize([0.0])[0], amp, atol=1e-12)

    step = Step(time=1.0, value=GAINS, before=np.full(6, -1.0))
    d = step.realize([0.0, 0.999, 1.0, 1.5])
    np.testing.assert_array_equal(d[:2], np.full((2, 6), -1.0))
    np.testing.assert_array_equal(d[2:], np.tile(GAINS, (2, 1)))  # right-continuous at t == time
    np.testing.assert_array_equal(Step(time=1.0, value=GAINS).realize([0.0])[0], np.zeros(6))


def test_sum_adds_parts_and_forwards_trial() -> None:
    g = gust()
    parts = (PaperDisturbance(gains=GAINS), Constant(np.ones(6)), g)
    total = Sum(list(parts))  # type: ignore[arg-type]  # lists accepted, stored as tuple
    assert isinstance(total.parts, tuple)
    for trial in (0, 3):
        expected = sum(p.realize(T, trial) for p in parts)
        np.testing.assert_allclose(total.realize(T, trial), expected, rtol=0, atol=1e-12)
    assert not np.allclose(total.realize(T, 0), total.realize(T, 1))  # through the gust
    np.testing.assert_array_equal(Sum(()).realize(T), np.zeros((T.size, 6)))


def test_sum_rejects_bad_parts() -> None:
    with pytest.raises(ValueError, match=r"^parts\[1\]: expected a disturbance"):
        Sum((Zero(), 3.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^parts: expected a sequence"):
        Sum(Zero())  # type: ignore[arg-type]

    class Flat:
        def realize(self, times: np.ndarray, trial: int = 0) -> np.ndarray:
            return np.zeros(6)  # wrong shape; must not broadcast silently

    with pytest.raises(ValueError, match=r"^parts\[0\]: realize returned shape \(6,\)"):
        Sum((Flat(),)).realize(T)


def test_models_are_frozen_and_hashable() -> None:
    p = PaperDisturbance(gains=[1, 1, 1, 1, 1, 1])
    assert p.gains == (1.0,) * 6 and isinstance(p.gains, tuple)
    assert p == PaperDisturbance() and hash(p) == hash(PaperDisturbance())
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.offset = 3.0  # type: ignore[misc]
    models = {Sum((p, gust(mean_wind=[1, 2, 3]))), MeasurementNoise(0.1, seed=1), Zero()}
    assert len(models) == 3


# --------------------------------------------------------------------------- Dryden gust


def test_gust_same_seed_and_trial_bit_identical() -> None:
    a = gust().realize(T, trial=2)
    b = gust().realize(T.copy(), trial=2)  # a fresh but equal instance
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, gust().realize(T, trial=2))  # no state between calls


def test_gust_seeds_and_trials_differ_unless_repeat() -> None:
    base = gust().realize(T, trial=0)
    assert not np.allclose(base, gust(seed=8).realize(T, trial=0))
    assert not np.allclose(base, gust().realize(T, trial=1))
    rep = gust(repeat=True)
    np.testing.assert_array_equal(rep.realize(T, 0), rep.realize(T, 5))
    assert not np.allclose(rep.realize(T, 0), gust(seed=8, repeat=True).realize(T, 0))


def test_gust_does_not_use_or_consume_global_rng() -> None:
    # The legacy global RNG is used here on purpose: the model must neither read nor advance it.
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(1)  # noqa: NPY002
    first = gust().realize(T)
    np.random.seed(2)  # noqa: NPY002
    second = gust().realize(T)
    np.testing.assert_array_equal(first, second)
    np.random.set_state(state)  # noqa: NPY002
    untouched = np.random.random()  # noqa: NPY002
    np.random.set_state(state)  # noqa: NPY002
    gust().realize(T)
    assert np.random.random() == untouched  # noqa: NPY002  (nothing was drawn)


def test_gust_sign_convention_and_zero_torque() -> None:
    # No turbulence, steady wind +2 m/s along x: pushes the vehicle towards +x, so with the
    # plant's "-d/m" convention d_x must be negative.
    g = DrydenGust(0.0, seed=0, drag=0.5, mean_wind=(2.0, 0.0, -1.0))
    d = g.realize(T)
    np.testing.assert_array_equal(d, np.tile([-1.0, 0.0, 0.5, 0.0, 0.0, 0.0], (T.size, 1)))
    turbulent = gust(drag=0.4)
    np.testing.assert_array_equal(turbulent.realize(T)[:, 3:], 0.0)
    np.testing.assert_allclose(turbulent.realize(T)[:, :3], -0.4 * turbulent.wind(T), rtol=1e-15)


def test_dryden_std_and_lag1_autocorrelation_match_theory() -> None:
    sigma = 2.0
    g = DrydenGust(sigma, seed=11, length_scale=10.0, airspeed=5.0)  # T = 2 s
    dt = 1.0  # dt / T = 0.5: exact a = 0.607, Euler would give 0.5 and a wrong variance
    w = g.wind(np.arange(100_000) * dt)
    a = math.exp(-dt / g.time_constant)
    assert g.lag_correlation(dt) == pytest.approx(a)
    for axis in range(3):
        # Sampling s.d. of the std estimate ~0.4 %, of the lag-1 estimate ~0.003.
        assert w[:, axis].std() == pytest.approx(sigma, rel=0.03)
        assert lag1(w[:, axis]) == pytest.approx(a, abs=0.02)
        assert abs(w[:, axis].mean()) < 0.1  # s.d. of the mean ~0.013


def test_dryden_fine_grid_correlation() -> None:
    g = DrydenGust(1.0, seed=3, length_scale=1.0, airspeed=1.0)  # T = 1 s
    dt = 0.05
    w = g.wind(np.arange(60_000) * dt)[:, 0]
    assert w.std() == pytest.approx(1.0, rel=0.06)
    assert lag1(w) == pytest.approx(math.exp(-dt), abs=0.005)
    ten = w - w.mean()
    lag20 = float(np.dot(ten[:-20], ten[20:]) / np.dot(ten, ten))
    assert lag20 == pytest.approx(math.exp(-1.0), abs=0.06)


def test_dryden_starts_stationary() -> None:
    # The first sample over many independent trials must already have variance sigma^2
    # (a process started at 0 would have exactly zero there).
    g = DrydenGust(3.0, seed=5)
    first = np.array([g.wind([0.0, 0.01], trial=k)[0] for k in range(3000)])
    assert first.std() == pytest.approx(3.0, rel=0.05)


def test_dryden_nonuniform_grid_uses_exact_per_step_decay() -> None:
    g = DrydenGust(1.0, seed=9, length_scale=1.0, airspeed=1.0)  # T = 1 s
    steps = np.tile([0.2, 1.0], 20_000)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    w = g.wind(t)
    x = w - w.mean(axis=0)
    var = np.mean(x**2)
    short = np.mean(x[0:-1:2] * x[1::2]) / var  # pairs separated by 0.2 s
    long = np.mean(x[1:-1:2] * x[2::2]) / var  # pairs separated by 1.0 s
    assert short == pytest.approx(math.exp(-0.2), abs=0.03)
    assert long == pytest.approx(math.exp(-1.0), abs=0.03)
    assert np.sqrt(var) == pytest.approx(1.0, rel=0.05)


def test_dryden_uniform_and_general_paths_agree() -> None:
    t = np.arange(500) * 0.01
    jittered = t.copy()
    jittered[-1] += 1e-9  # beyond the uniform-grid tolerance: forces the per-step loop
    g = gust()
    np.testing.assert_allclose(g.wind(jittered)[:-1], g.wind(t)[:-1], rtol=0, atol=1e-9)


def test_dryden_prefix_repeated_times_and_zero_intensity() -> None:
    g = gust()
    long = g.wind(T)
    np.testing.assert_allclose(g.wind(T[:50]), long[:50], rtol=0, atol=1e-12)
    held = g.wind([0.0, 0.1, 0.1, 0.2])
    np.testing.assert_array_equal(held[1], held[2])  # zero step: no decay, no new noise
    np.testing.assert_array_equal(gust(intensity=0.0).realize(T), np.zeros((T.size, 6)))


# --------------------------------------------------------------------------- measurement noise


def test_measurement_noise_seeding_and_shape() -> None:
    noise = MeasurementNoise(0.1, seed=4)
    a = noise.sample(200, trial=1)
    assert a.shape == (200, 12) and a.dtype == np.float64
    np.testing.assert_array_equal(a, MeasurementNoise(0.1, seed=4).sample(200, trial=1))
    assert not np.allclose(a, noise.sample(200, trial=2))
    assert not np.allclose(a, MeasurementNoise(0.1, seed=5).sample(200, trial=1))
    np.testing.assert_array_equal(noise.sample(50, trial=1), a[:50])
    rep = MeasurementNoise(0.1, seed=4, repeat=True)
    np.testing.assert_array_equal(rep.sample(20, 0), rep.sample(20, 9))
    assert noise.sample(0).shape == (0, 12)


def test_measurement_noise_std_per_state() -> None:
    std = np.array([0.01, 0.02, 0.03, 0.0, 0.1, 0.2, 0.5, 1.0, 2.0, 0.05, 0.0, 3.0])
    noise = MeasurementNoise(std, seed=0)
    x = noise.sample(40_000)
    np.testing.assert_allclose(x.std(axis=0), std, rtol=0.03)
    np.testing.assert_array_equal(x[:, [3, 10]], 0.0)
    assert np.all(np.abs(x.mean(axis=0)) <= 0.03 * std + 1e-15)
    assert MeasurementNoise(0.2, seed=0).std == (0.2,) * 12


def test_measurement_noise_validation() -> None:
    with pytest.raises(ValueError, match=r"^std: expected a scalar or 12 finite values, got 11"):
        MeasurementNoise([0.1] * 11, seed=0)
    with pytest.raises(ValueError, match=r"^std: expected non-negative"):
        MeasurementNoise(-0.1, seed=0)
    with pytest.raises(ValueError, match=r"^n: "):
        MeasurementNoise(0.1, seed=0).sample(-1)
    with pytest.raises(ValueError, match=r"^trial: "):
        MeasurementNoise(0.1, seed=0).sample(3, trial=-1)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: PaperDisturbance(gains=[1.0] * 5), r"^gains: expected 6 finite values, got 5$"),
        (lambda: PaperDisturbance(gains=[1, 1, 1, np.nan, 1, 1]), r"^gains: .*non-finite"),
        (lambda: PaperDisturbance(gains="111111"), r"^gains: "),
        (lambda: PaperDisturbance(offset=np.inf), r"^offset: "),
        (lambda: PaperDisturbance(frequency=0.0), r"^frequency: expected a value > 0"),
        (lambda: Constant([[1.0] * 6]), r"^value: .*shape \(1, 6\)"),
        (lambda: Sinusoid(amplitude=[1.0] * 6, frequency=-1.0), r"^frequency: "),
        (lambda: Sinusoid(amplitude=[1.0] * 6, frequency=1.0, phase=[0.0] * 3), r"^phase: "),
        (lambda: Sinusoid(amplitude=1.0, frequency=1.0), r"^amplitude: "),
        (lambda: Step(time=np.nan, value=[0.0] * 6), r"^time: "),
        (lambda: Step(time=0.0, value=[0.0] * 6, before=[0.0] * 7), r"^before: "),
        (lambda: DrydenGust(-1.0, seed=0), r"^intensity: expected a value >= 0"),
        (lambda: DrydenGust(1.0, seed=0, length_scale=0.0), r"^length_scale: "),
        (lambda: DrydenGust(1.0, seed=0, airspeed=-5.0), r"^airspeed: "),
        (lambda: DrydenGust(1.0, seed=0, drag=-0.1), r"^drag: "),
        (lambda: DrydenGust(1.0, seed=-1), r"^seed: "),
        (lambda: DrydenGust(1.0, seed=1.5), r"^seed: "),  # type: ignore[arg-type]
        (lambda: DrydenGust(1.0, seed=True), r"^seed: "),
        (lambda: DrydenGust(1.0, seed=0, repeat="false"), r"^repeat: expected a bool"),  # type: ignore[arg-type]
        (lambda: DrydenGust(1.0, seed=0, mean_wind=[1.0, 2.0]), r"^mean_wind: .*got 2$"),
    ],
)
def test_validation_errors_name_the_field(build: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build()  # type: ignore[operator]


@pytest.mark.parametrize(
    ("times", "message"),
    [
        (np.zeros((3, 2)), r"^times: expected a 1-D array"),
        ([0.0, 1.0, 0.5], r"^times: expected a monotone"),
        ([0.0, np.nan], r"^times: expected finite"),
    ],
)
def test_bad_time_grids_rejected(times: object, message: str) -> None:
    for model in (PaperDisturbance(), gust()):
        with pytest.raises(ValueError, match=message):
            model.realize(times)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^trial: "):
        gust().realize(T, trial=-1)


# --------------------------------------------------------------------------- registry


def test_registry_keys_and_classes() -> None:
    assert {"paper", "constant", "sinusoid", "step", "dryden", "zero"} <= set(DISTURBANCES)
    assert DISTURBANCES["paper"] is PaperDisturbance and DISTURBANCES["dryden"] is DrydenGust


def test_make_disturbance_builds_equal_objects() -> None:
    assert make_disturbance({"type": "paper", "gains": list(GAINS)}) == PaperDisturbance(GAINS)
    assert make_disturbance({"type": "zero"}) == Zero()
    built = make_disturbance(
        {
            "type": "sum",
            "parts": [
                {"type": "paper"},
                {"type": "dryden", "intensity": 1.5, "seed": 7, "repeat": True},
                {"type": "step", "time": 1, "value": [1, 0, 0, 0, 0, 0]},
            ],
        }
    )
    expected = Sum((PaperDisturbance(), gust(repeat=True), Step(1.0, [1, 0, 0, 0, 0, 0])))
    assert built == expected
    np.testing.assert_array_equal(built.realize(T, 2), expected.realize(T, 2))
    assert make_measurement_noise({"std": 0.1, "seed": 2}) == MeasurementNoise(0.1, 2)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (
            {"type": "paper", "gainz": [1] * 6},
            "disturbance.gainz: unknown key; expected one of gains, offset, amplitude, frequency",
        ),
        ({"type": "warp"}, "disturbance.type: unknown disturbance type 'warp'"),
        ({"gains": [1] * 6}, "disturbance.type: missing required key"),
        ({"type": "constant"}, "disturbance.value: missing required key"),
        ({"type": "paper", "gains": [1] * 5}, "disturbance.gains: expected 6 finite values, got 5"),
        (
            {"type": "sum", "parts": [{"type": "zero"}, {"type": "dryden", "intensity": 1}]},
            r"disturbance.parts[1].seed: missing required key",
        ),
        (
            {"type": "sum", "parts": [{"type": "zero", "scale": 2}]},
            "disturbance.parts[0].scale: unknown key",
        ),
        ({"type": "sum", "parts": {"type": "zero"}}, "disturbance.parts: expected a list"),
        ([("type", "paper")], "disturbance: expected a mapping, got list"),
    ],
)
def test_make_disturbance_errors_name_the_key(spec: object, message: str) -> None:
    with pytest.raises(ValueError) as info:
        make_disturbance(spec)  # type: ignore[arg-type]
    assert str(info.value).startswith(message)


def test_make_measurement_noise_errors() -> None:
    with pytest.raises(ValueError, match=r"^measurement_noise\.sd: unknown key; expected one of"):
        make_measurement_noise({"sd": 0.1, "seed": 0})
    with pytest.raises(ValueError, match=r"^measurement_noise\.std: expected non-negative"):
        make_measurement_noise({"std": -1.0, "seed": 0})


def test_scaled_multiplies_its_part_and_is_built_from_a_spec():
    from quadilc.disturbances import Scaled, make_disturbance

    t = np.array([0.0, 0.25])
    base = PaperDisturbance(gains=(1, 0, 0, 0, 0, 0))
    assert np.allclose(Scaled(part=base, factor=0.5).realize(t)[:, 0], [5.0, 15.0])
    d = make_disturbance({"type": "scaled", "factor": 2.0, "part": {"type": "paper"}})
    assert np.allclose(d.realize(t)[:, 3], [20.0, 60.0])
    with pytest.raises(ValueError, match="factor"):
        Scaled(part=base, factor=-1.0)
