"""Trajectory references: exact derivatives, paper lemniscate, yaw modes, validation, registry."""

import math

import numpy as np
import pytest

from quadilc.references import (
    REFERENCES,
    Circle,
    FigureEight,
    FlatOutput,
    Helix,
    Hover,
    Lemniscate,
    Reference,
    Step,
    YawSpec,
    make_reference,
)

H = 1e-4  # finite-difference step (s)
RNG_SEED = 12345


def _times(ref: Reference, n: int = 60) -> np.ndarray:
    rng = np.random.default_rng(RNG_SEED)
    if isinstance(ref, Step):
        # Cover before / during / after the transition but keep 10 h clear of the knots,
        # where the 5th derivative (and so the FD error term) jumps.
        t = rng.uniform(ref.t_step - 1.0, ref.t_step + ref.duration + 1.0, n)
        knots = np.array([ref.t_step, ref.t_step + ref.duration])
        return t[np.min(np.abs(t[:, None] - knots), axis=1) > 10 * H]
    return rng.uniform(-5.0, 25.0, n)


def _fd_check(f: np.ndarray, fp: np.ndarray, fm: np.ndarray, exact: np.ndarray) -> None:
    fd = (fp - fm) / (2 * H)
    scale = max(1.0, float(np.max(np.abs(exact))))
    # Truncation error is ~ h^2/6 * |f'''| ~ 1e-9 scale; 1e-6 leaves room for rounding
    # (~eps |f| / h) while any wrong derivative formula is off by O(scale).
    np.testing.assert_allclose(exact, fd, rtol=0, atol=1e-6 * scale)


ALL_DEFAULTS = [cls() for cls in REFERENCES.values()]
TANGENT_REFS = [
    Lemniscate(yaw=YawSpec.tangent()),
    Circle(radius=2.0, omega=-0.9, yaw=YawSpec.tangent()),
    FigureEight(a=3.0, b=1.5, omega=1.1, yaw=YawSpec.tangent()),
    Helix(radius=1.5, omega=0.8, vz=0.3, yaw=YawSpec.tangent()),
]


@pytest.mark.parametrize("ref", ALL_DEFAULTS + TANGENT_REFS[1:], ids=lambda r: repr(r)[:40])
def test_each_derivative_matches_finite_difference_of_previous(ref):
    t = _times(ref)
    d, dp, dm = (ref.evaluate(x).derivatives for x in (t, t + H, t - H))
    for k in range(1, 5):
        _fd_check(d[k - 1], dp[k - 1], dm[k - 1], d[k])
    # Not trivially zero: every reference except hover moves somewhere in the sample.
    if not isinstance(ref, Hover):
        assert np.max(np.abs(d[1:])) > 1e-3


def test_step_snap_is_nonzero_and_continuous_at_knots():
    ref = Step(p0=(0, 0, 0), p1=(1, 2, 3), t_step=0.5, duration=1.5)
    eps = 1e-9  # snap ~ 1e4 * (t - knot) nearby; a 7th-order blend would jump by ~1e2 here
    for knot in (ref.t_step, ref.t_step + ref.duration):
        d = ref.evaluate([knot - eps, knot + eps]).derivatives
        np.testing.assert_allclose(d[:, 0], d[:, 1], atol=1e-5)  # C^4 across the knot
    mid = ref.evaluate(ref.t_step + ref.duration / 2)
    np.testing.assert_allclose(mid.position[0], [0.5, 1.0, 1.5], atol=1e-12)
    ends = ref.evaluate([0.0, 5.0])
    np.testing.assert_allclose(ends.position, [[0, 0, 0], [1, 2, 3]])
    np.testing.assert_array_equal(ends.derivatives[1:], 0.0)
    assert np.max(np.abs(ref.evaluate(np.linspace(0.5, 2.0, 50)).snap)) > 1.0


@pytest.mark.parametrize("ref", TANGENT_REFS, ids=lambda r: type(r).__name__)
def test_tangent_yaw_follows_velocity_and_rates_match_fd(ref):
    t = _times(ref)
    out, op, om = (ref.evaluate(x) for x in (t, t + H, t - H))
    np.testing.assert_allclose(
        out.yaw, np.arctan2(out.velocity[:, 1], out.velocity[:, 0]), rtol=0, atol=1e-15
    )
    dyaw = np.angle(np.exp(1j * (op.yaw - om.yaw)))  # unwrap across +-pi
    np.testing.assert_allclose(out.yaw_rate, dyaw / (2 * H), atol=1e-6)
    _fd_check(out.yaw_rate, op.yaw_rate, om.yaw_rate, out.yaw_acceleration)
    if isinstance(ref, Circle | Helix):  # uniform turning: yaw rate is omega, no acceleration
        np.testing.assert_allclose(out.yaw_rate, ref.omega, rtol=1e-12)
    else:
        assert np.max(np.abs(out.yaw_acceleration)) > 1e-2


def test_tangent_yaw_on_circle_is_analytic():
    w = 0.7
    ref = Circle(radius=1.3, omega=w, yaw=YawSpec.tangent())
    t = np.linspace(0.0, 20.0, 41)
    out = ref.evaluate(t)
    expected = np.angle(np.exp(1j * (w * t + np.pi / 2)))
    np.testing.assert_allclose(np.exp(1j * out.yaw), np.exp(1j * expected), atol=1e-12)
    np.testing.assert_allclose(out.yaw_rate, w, rtol=1e-12)
    np.testing.assert_allclose(out.yaw_acceleration, 0.0, atol=1e-12)


@pytest.mark.parametrize("cls", list(REFERENCES.values()), ids=list(REFERENCES))
def test_rate_and_constant_yaw(cls):
    t = np.array([0.0, 1.5, 4.0])
    out = cls(yaw=YawSpec.rate(0.3)).evaluate(t)
    np.testing.assert_allclose(out.yaw, 0.3 * t)
    np.testing.assert_allclose(out.yaw_rate, 0.3)
    np.testing.assert_array_equal(out.yaw_acceleration, 0.0)
    out = cls(yaw=YawSpec.constant(-1.2)).evaluate(t)
    np.testing.assert_array_equal(out.yaw, -1.2)
    np.testing.assert_array_equal(out.yaw_rate, 0.0)
    np.testing.assert_array_equal(cls().evaluate(t).yaw, 0.0)


def test_tangent_undefined_raises():
    with pytest.raises(ValueError, match="^yaw:"):
        Hover(yaw=YawSpec.tangent())
    ref = Step(yaw=YawSpec.tangent())
    ref.evaluate(ref.t_step + 0.5 * ref.duration)  # moving: fine
    with pytest.raises(ValueError, match=r"^yaw: 'tangent' is undefined.*t=0\.5 s"):
        ref.evaluate([ref.t_step + 0.5 * ref.duration, 0.5])


def test_lemniscate_matches_paper_formulas_and_period():
    ref = Lemniscate()
    assert (ref.a, ref.b, ref.c, ref.omega, ref.z0) == (6.0, 4.0, 1.0, math.pi / 5, 0.0)
    t = np.random.default_rng(7).uniform(-50.0, 50.0, 200)
    s, c = np.sin(np.pi / 5 * t), np.cos(np.pi / 5 * t)
    expected = np.column_stack([6 * s * c / (1 + s**2), 4 * c / (1 + s**2), s])
    np.testing.assert_allclose(ref.evaluate(t).position, expected, rtol=0, atol=1e-13)
    assert ref.period == pytest.approx(10.0, rel=1e-15)
    # Non-default parameters are used by the formula.
    other = Lemniscate(a=2.0, b=3.0, c=0.5, omega=1.0, z0=1.0).evaluate(1.0).position[0]
    s1, c1 = math.sin(1.0), math.cos(1.0)
    np.testing.assert_allclose(
        other, [2 * s1 * c1 / (1 + s1**2), 3 * c1 / (1 + s1**2), 0.5 * s1 + 1]
    )


@pytest.mark.parametrize(
    ("ref", "period"),
    [
        (Lemniscate(), 10.0),
        (Lemniscate(omega=-2.0), math.pi),
        (Circle(omega=0.5), 4 * math.pi),
        (FigureEight(omega=2.0), math.pi),
        (Helix(vz=0.0, omega=1.0), 2 * math.pi),
        (Helix(vz=0.2), None),
        (Hover(), None),
        (Step(), None),
    ],
    ids=lambda x: repr(x)[:30],
)
def test_period_value_and_repetition(ref, period):
    assert ref.period == (pytest.approx(period) if period is not None else None)
    if period is not None:
        t = np.linspace(0.0, period, 17)
        a, b = ref.evaluate(t).derivatives, ref.evaluate(t + period).derivatives
        np.testing.assert_allclose(a, b, atol=1e-10)
        # ...and not periodic with half the period (so the value is the smallest one).
        c = ref.evaluate(t + period / 2).derivatives
        assert np.max(np.abs(a - c)) > 1e-3


def test_other_shapes_formulas():
    t = np.array([0.3, 2.0])
    c = Circle(radius=2.0, omega=0.5, altitude=3.0, center=(1.0, -1.0)).evaluate(t)
    np.testing.assert_allclose(
        c.position, np.column_stack([1 + 2 * np.cos(0.5 * t), -1 + 2 * np.sin(0.5 * t), [3, 3]])
    )
    f = FigureEight(a=2.0, b=1.0, omega=1.0, altitude=1.5).evaluate(t)
    np.testing.assert_allclose(
        f.position, np.column_stack([2 * np.sin(t), np.sin(t) * np.cos(t), [1.5, 1.5]])
    )
    h = Helix(radius=1.0, omega=1.0, vz=0.5, z0=2.0).evaluate(t)
    np.testing.assert_allclose(h.position[:, 2], 2.0 + 0.5 * t)
    np.testing.assert_allclose(h.velocity[:, 2], 0.5)
    hv = Hover(point=(1.0, 2.0, 3.0)).evaluate(t)
    np.testing.assert_array_equal(hv.position, [[1, 2, 3], [1, 2, 3]])
    np.testing.assert_array_equal(hv.derivatives[1:], 0.0)


@pytest.mark.parametrize("cls", list(REFERENCES.values()), ids=list(REFERENCES))
def test_scalar_and_array_time_shapes(cls):
    ref = cls()
    assert isinstance(ref, Reference)
    scalar = ref.evaluate(1.25)
    arr = ref.evaluate(np.array([1.25, 3.0, 7.5]))
    assert isinstance(scalar, FlatOutput)
    assert scalar.position.shape == (1, 3) and scalar.snap.shape == (1, 3)
    assert scalar.yaw.shape == (1,) and scalar.yaw_acceleration.shape == (1,)
    assert arr.derivatives.shape == (5, 3, 3) and arr.yaw_rate.shape == (3,)
    assert len(arr) == 3
    np.testing.assert_array_equal(scalar.derivatives[:, 0], arr.derivatives[:, 0])
    np.testing.assert_array_equal(ref.evaluate([1.25]).derivatives, scalar.derivatives)
    np.testing.assert_array_equal(arr.derivatives[2], arr.acceleration)
    assert ref.evaluate(np.array([])).position.shape == (0, 3)
    with pytest.raises(ValueError, match="^t:"):
        ref.evaluate(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="^t:"):
        ref.evaluate([0.0, np.nan])


@pytest.mark.parametrize(
    ("cls", "field", "bad"),
    [
        (Lemniscate, "a", 0.0),
        (Lemniscate, "b", -1.0),
        (Lemniscate, "c", -0.1),
        (Lemniscate, "omega", 0.0),
        (Lemniscate, "z0", math.nan),
        (Circle, "radius", -1.0),
        (Circle, "omega", math.inf),
        (Circle, "altitude", "high"),
        (Circle, "center", (0.0, 0.0, 0.0)),
        (FigureEight, "a", -2.0),
        (FigureEight, "b", 0.0),
        (FigureEight, "altitude", math.nan),
        (Helix, "radius", 0.0),
        (Helix, "vz", math.inf),
        (Helix, "omega", 0.0),
        (Hover, "point", (1.0, 2.0)),
        (Hover, "point", (1.0, math.nan, 2.0)),
        (Step, "duration", 0.0),
        (Step, "t_step", math.nan),
        (Step, "p1", "abc"),
        (Circle, "yaw", "sideways"),
        (Circle, "yaw", [1, 2]),
    ],
)
def test_invalid_parameters_raise_naming_field(cls, field, bad):
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        cls(**{field: bad})


def test_error_message_format():
    with pytest.raises(ValueError, match=r"^radius: must be > 0, got -1\.0$"):
        Circle(radius=-1.0)


def test_params_are_normalised_and_hashable():
    c = Circle(radius=2, center=[1, 2], yaw=0.5)  # type: ignore[arg-type]  # config-style
    assert c.radius == 2.0 and isinstance(c.radius, float)
    assert c.center == (1.0, 2.0)
    assert c.yaw == YawSpec("constant", 0.5)
    assert hash(c) == hash(Circle(radius=2.0, center=(1.0, 2.0), yaw=YawSpec.constant(0.5)))
    with pytest.raises(AttributeError):
        c.radius = 3.0  # type: ignore[misc]


def test_yaw_spec_validation_and_parse():
    with pytest.raises(ValueError, match="^mode:"):
        YawSpec("spin")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^value:"):
        YawSpec("rate", math.nan)
    with pytest.raises(ValueError, match="^value:"):
        YawSpec("tangent", 1.0)
    assert YawSpec.parse("tangent") == YawSpec("tangent")
    assert YawSpec.parse(0.25) == YawSpec("constant", 0.25)
    assert YawSpec.parse({"mode": "rate", "value": 0.1}) == YawSpec("rate", 0.1)
    with pytest.raises(ValueError, match=r"^yaw\.mode:"):
        YawSpec.parse({"mode": "spin"})
    with pytest.raises(ValueError, match=r"^yaw\.rate:"):
        YawSpec.parse({"mode": "rate", "rate": 0.1})


def test_registry_and_make_reference():
    assert set(REFERENCES) == {"lemniscate", "circle", "figure8", "helix", "hover", "step"}
    for key, cls in REFERENCES.items():
        assert cls.name == key
        assert isinstance(make_reference(key), cls)
    ref = make_reference("circle", radius=2.5, yaw="tangent")
    assert isinstance(ref, Circle) and ref.radius == 2.5 and ref.yaw.mode == "tangent"
    assert make_reference("lemniscate").evaluate(0.0).position.tolist() == [[0.0, 4.0, 0.0]]


def test_make_reference_errors():
    with pytest.raises(ValueError, match=r"^reference: unknown name 'xyz'; choose from .*circle"):
        make_reference("xyz")
    with pytest.raises(ValueError, match=r"^reference\.radiuss: unknown parameter.*radius"):
        make_reference("circle", radiuss=1.0)
    with pytest.raises(ValueError, match="^radius:"):
        make_reference("circle", radius=0.0)
