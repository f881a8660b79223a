"""S-curve planner: Table 1 durations, closed-form degenerate cases, continuity, bounds, integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pchps_daemon.core.params import describe
from pchps_daemon.core.trajectory import TABLE1, RefSample, SCurve, SCurveLimits, table1

MM = 1e-3
REL = 1e-12


def mm_limits(j: float, a: float, v: float) -> SCurveLimits:
    return SCurveLimits(jerk=j * MM, accel=a * MM, speed=v * MM)


def approx(x: float, scale: float = 1.0) -> object:
    return pytest.approx(x, rel=REL, abs=REL * scale)


def seg_bounds(s: SCurve) -> list[float]:
    """Knot times from the public segment durations."""
    out = [0.0]
    for d in s.segment_durations:
        out.append(out[-1] + d)
    return out


def left_limit(s: SCurve, t: float, delta: float) -> tuple[float, float, float]:
    """State just before ``t``: sample at ``t - delta`` and propagate with its own derivatives.

    Inside one segment the profile is a cubic, so this Taylor step is exact up to rounding; it gives the
    left limit without access to the internals.
    """
    r = s.sample(t - delta)
    pos = r.pos + r.vel * delta + r.acc * delta**2 / 2 + r.jerk * delta**3 / 6
    vel = r.vel + r.acc * delta + r.jerk * delta**2 / 2
    acc = r.acc + r.jerk * delta
    return pos, vel, acc


def check_continuity(s: SCurve, tol: float) -> None:
    """|jump| of pos/vel/acc at every knot below ``tol`` plus the unavoidable float-time term.

    Knot times are sums of durations, rounded to ~eps*T; a value changing at rate r then moves by
    r*eps*T. For Table 1 (T <= 9 s, rates <= 1e-2) that term is ~1e-17, far below 1e-12.
    """
    eps_t = 8 * np.finfo(float).eps * s.duration
    lim = s.limits
    tol_p, tol_v, tol_a = tol + lim.speed * eps_t, tol + lim.accel * eps_t, tol + lim.jerk * eps_t
    tb = seg_bounds(s)
    for k in range(1, 8):
        seglen = s.segment_durations[k - 1]
        if seglen == 0.0:
            continue
        delta = min(1e-6, seglen / 2)
        left = left_limit(s, tb[k], delta)
        right = s.sample(tb[k])
        assert abs(left[0] - right.pos) < tol_p, (k, left, right)
        assert abs(left[1] - right.vel) < tol_v, (k, left, right)
        assert abs(left[2] - right.acc) < tol_a, (k, left, right)


# ---------------------------------------------------------------------------------------------- Table 1


@pytest.mark.parametrize(
    ("cond", "total", "segs"),
    [
        (1, 6.0, (1.0, 0.0, 1.0, 2.0, 1.0, 0.0, 1.0)),
        (2, 9.0, (1.0, 0.0, 1.0, 5.0, 1.0, 0.0, 1.0)),
        (3, 6.5, (1.0, 1.0, 1.0, 0.5, 1.0, 1.0, 1.0)),
        (4, 5.5, (1.0, 0.0, 1.0, 1.5, 1.0, 0.0, 1.0)),
    ],
)
def test_table1_durations(cond: int, total: float, segs: tuple[float, ...]) -> None:
    limits, travel = table1(cond)
    s = SCurve.plan(0.27, travel, limits)
    assert s.duration == approx(total)
    assert s.segment_durations == tuple(approx(x) for x in segs)
    # Closed form with a cruise and a_max reached (V J >= A^2 in all four conditions).
    J, A, V = limits.jerk, limits.accel, limits.speed
    assert V * J >= A * A
    assert s.duration == approx(travel / V + V / A + A / J)
    assert s.peak_speed == approx(V)
    assert s.peak_accel == approx(A)
    end = s.sample(s.duration)
    assert end == RefSample(0.27 + travel, 0.0, 0.0, 0.0)
    assert s.end == 0.27 + travel


def test_table1_values_and_errors() -> None:
    assert sorted(TABLE1) == [1, 2, 3, 4]
    lim, travel = table1(3)
    assert (lim.jerk, lim.accel, lim.speed, travel) == approx_tuple((5e-3, 5e-3, 10e-3, 35e-3))
    lim, travel = table1(4)
    assert (lim.jerk, lim.accel, lim.speed, travel) == approx_tuple((10e-3, 10e-3, 10e-3, 35e-3))
    assert table1(1)[1] == pytest.approx(20e-3)
    for bad in (0, 5, -1, 2.5, True, "1"):
        with pytest.raises(ValueError, match="1, 2, 3, 4"):
            table1(bad)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        TABLE1[5] = TABLE1[1]  # type: ignore[index]


def approx_tuple(xs: tuple[float, ...]) -> tuple[object, ...]:
    return tuple(pytest.approx(x, rel=1e-15) for x in xs)


@pytest.mark.parametrize("cond", [1, 2, 3, 4])
def test_table1_continuity_and_bounds(cond: int) -> None:
    limits, travel = table1(cond)
    s = SCurve.plan(0.27, travel, limits)
    check_continuity(s, 1e-12)
    check_bounds(s, n=20001)


def check_bounds(s: SCurve, n: int) -> None:
    lim = s.limits
    ts = np.linspace(-0.5, s.duration + 0.5, n)
    ts = np.concatenate([ts, np.asarray(seg_bounds(s))])
    out = [0.0] * 4
    sign = math.copysign(1.0, s.travel)
    lo, hi = min(s.start, s.end), max(s.start, s.end)
    slack = 4 * np.finfo(float).eps * (abs(s.start) + abs(s.travel))
    for t in ts:
        s.sample_into(float(t), out)
        pos, vel, acc, jerk = out
        assert abs(vel) <= lim.speed * (1 + REL)
        assert abs(acc) <= lim.accel * (1 + REL)
        assert abs(jerk) <= lim.jerk
        assert jerk in (0.0, lim.jerk, -lim.jerk)
        assert vel * sign >= -REL * lim.speed  # never moves backwards
        assert lo - slack <= pos <= hi + slack


# ---------------------------------------------------------------------------------------------- degenerate


def test_accel_limit_not_reached_with_cruise() -> None:
    # J = 2, A = 10, V = 8 mm: V J = 16 < A^2 = 100 -> Tj = sqrt(V/J) = 2 s, peak accel sqrt(V J) = 4.
    # Acceleration phase 2 Tj = 4 s covers V * 4 / 2 = 16 mm; L = 50 mm -> cruise (50 - 32)/8 = 2.25 s.
    s = SCurve.plan(0.0, 50 * MM, mm_limits(2, 10, 8))
    assert s.segment_durations == tuple(approx(x) for x in (2, 0, 2, 2.25, 2, 0, 2))
    assert s.duration == approx(10.25)
    assert s.duration == approx(50 / 8 + 2 * math.sqrt(8 / 2))  # L/V + 2 sqrt(V/J)
    assert s.peak_accel == approx(4 * MM)
    assert s.peak_speed == approx(8 * MM)
    assert s.sample(1.0).acc == approx(2 * MM)  # jerk * t on the first ramp
    assert s.sample(s.duration).pos == approx(50 * MM)
    check_continuity(s, 1e-12)
    check_bounds(s, 5001)


def test_short_travel_without_constant_accel() -> None:
    # Ta = Tv = 0: four ramps of Tj; v_p = J Tj^2, L = 2 v_p (2 Tj) / 2 ... = 2 J Tj^3.
    # J = 5 mm/s^3, Tj = 0.5 s -> L = 1.25 mm, v_p = 1.25 mm/s, a_p = 2.5 mm/s^2, T = 2 s.
    J = 5.0
    tj = 0.5
    L = 2 * J * tj**3
    s = SCurve.plan(0.1, L * MM, mm_limits(J, 5, 5))
    assert s.segment_durations == tuple(approx(x) for x in (tj, 0, tj, 0, tj, 0, tj))
    assert s.duration == approx(4 * tj)
    assert s.peak_speed == approx(J * tj**2 * MM)
    assert s.peak_accel == approx(J * tj * MM)
    mid = s.sample(s.duration / 2)
    assert mid.pos == approx(0.1 + L * MM / 2)
    assert mid.vel == approx(1.25 * MM)
    assert mid.acc == pytest.approx(0.0, abs=1e-18)
    assert s.sample(tj).acc == approx(2.5 * MM)
    assert s.sample(s.duration).pos == 0.1 + L * MM
    check_continuity(s, 1e-12)
    check_bounds(s, 5001)


def test_short_travel_with_constant_accel() -> None:
    # Table 1 condition 3 limits (J=5, A=5, V=10 mm): Tj = A/J = 1 s, full speed needs 2 * 15 mm.
    # With Ta = 0.5 s: v_p = A (Tj + Ta) = 7.5 mm/s, L = v_p (2 Tj + Ta) = 18.75 mm, T = 4 Tj + 2 Ta = 5 s.
    A, tj, ta = 5.0, 1.0, 0.5
    vp = A * (tj + ta)
    L = vp * (2 * tj + ta)
    s = SCurve.plan(0.0, L * MM, mm_limits(5, A, 10))
    assert s.segment_durations == tuple(approx(x) for x in (tj, ta, tj, 0, tj, ta, tj))
    assert s.duration == approx(5.0)
    assert s.peak_speed == approx(vp * MM)
    assert s.peak_accel == approx(A * MM)
    assert s.sample(2.5).vel == approx(vp * MM)
    assert s.sample(2.5).pos == approx(L * MM / 2)
    check_continuity(s, 1e-12)
    check_bounds(s, 5001)


def test_short_travel_boundary_between_subcases() -> None:
    # L = 2 A^3 / J^2 = 10 mm with J = A = 5: peak accel just reached, Ta = 0, v_p = A^2/J = 5 mm/s.
    s = SCurve.plan(0.0, 10 * MM, mm_limits(5, 5, 10))
    assert s.segment_durations == tuple(approx(x) for x in (1, 0, 1, 0, 1, 0, 1))
    assert s.peak_speed == approx(5 * MM)
    # Durations are continuous across the boundary (no jump between the two closed forms).
    below = SCurve.plan(0.0, 10 * MM * (1 - 1e-9), mm_limits(5, 5, 10))
    above = SCurve.plan(0.0, 10 * MM * (1 + 1e-9), mm_limits(5, 5, 10))
    assert abs(below.duration - s.duration) < 1e-8
    assert abs(above.duration - s.duration) < 1e-8
    assert below.segment_durations[1] == 0.0
    assert above.segment_durations[1] > 0.0


def test_cruise_boundary_is_continuous() -> None:
    # Condition 3 limits, L = 30 mm is exactly twice the acceleration distance: Tv = 0 on both sides.
    lim = mm_limits(5, 5, 10)
    at = SCurve.plan(0.0, 30 * MM, lim)
    assert at.segment_durations == tuple(approx(x) for x in (1, 1, 1, 0, 1, 1, 1))
    for f in (1 - 1e-10, 1 + 1e-10):
        near = SCurve.plan(0.0, 30 * MM * f, lim)
        assert abs(near.duration - 6.0) < 1e-8
        assert abs(near.peak_speed - 10 * MM) < 1e-11


def test_zero_travel() -> None:
    s = SCurve.plan(0.2, 0.0, mm_limits(5, 5, 5))
    assert s.duration == 0.0
    assert s.segment_durations == (0.0,) * 7
    assert s.peak_speed == 0.0 and s.peak_accel == 0.0
    for t in (-1.0, 0.0, 1e-9, 1.0, math.inf, -math.inf):
        assert s.sample(t) == RefSample(0.2, 0.0, 0.0, 0.0)


def test_negative_travel_is_mirror() -> None:
    lim, travel = table1(3)
    up = SCurve.plan(0.3, travel, lim)
    down = SCurve.plan(0.3, -travel, lim)
    assert down.duration == up.duration
    assert down.segment_durations == up.segment_durations
    assert down.end == pytest.approx(0.3 - travel, rel=1e-15)
    for t in np.linspace(-0.1, up.duration + 0.1, 977):
        a, b = up.sample(float(t)), down.sample(float(t))
        assert b.pos - 0.3 == pytest.approx(-(a.pos - 0.3), rel=1e-12, abs=1e-15)
        assert (b.vel, b.acc, b.jerk) == (-a.vel, -a.acc, -a.jerk)
    check_continuity(down, 1e-12)
    check_bounds(down, 5001)


def test_rest_outside_profile_and_sample_into_matches_sample() -> None:
    lim, travel = table1(2)
    s = SCurve.plan(0.27, travel, lim)
    assert s.sample(-1e-9) == RefSample(0.27, 0.0, 0.0, 0.0)
    assert s.sample(-math.inf) == RefSample(0.27, 0.0, 0.0, 0.0)
    assert s.sample(s.duration + 5) == RefSample(0.27 + travel, 0.0, 0.0, 0.0)
    assert s.sample(0.0) == RefSample(0.27, 0.0, 0.0, lim.jerk)  # motion starts at t = 0
    out = [9.0] * 4
    for t in np.linspace(-1, s.duration + 1, 333):
        s.sample_into(float(t), out)
        r = s.sample(float(t))
        assert out == [r.pos, r.vel, r.acc, r.jerk]
    with pytest.raises(ValueError, match="t must be"):
        s.sample(math.nan)


def test_jerk_pattern() -> None:
    lim, travel = table1(3)
    s = SCurve.plan(0.0, travel, lim)
    tb = seg_bounds(s)
    mids = [(tb[k] + tb[k + 1]) / 2 for k in range(7)]
    J = lim.jerk
    assert [s.sample(t).jerk for t in mids] == [J, 0.0, -J, 0.0, -J, 0.0, J]


def test_knots_match_samples() -> None:
    lim, travel = table1(3)
    s = SCurve.plan(0.1, travel, lim)
    ks = s.knots
    assert len(ks) == 8
    assert ks[0] == (0.0, 0.1, 0.0, 0.0)
    assert ks[-1] == (s.duration, s.end, 0.0, 0.0)
    for t, pos, vel, acc in ks[:-1]:
        r = s.sample(t)
        assert (r.pos, r.vel, r.acc) == (pos, vel, acc)


# ---------------------------------------------------------------------------------------------- validation


@pytest.mark.parametrize("name", ["jerk", "accel", "speed"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_invalid_limits(name: str, bad: float) -> None:
    kw = {"jerk": 1.0, "accel": 1.0, "speed": 1.0, name: bad}
    with pytest.raises(ValueError, match=rf"SCurveLimits\.{name}") as ei:
        SCurveLimits(**kw)
    msg = str(ei.value)
    assert ("finite" in msg) and ("> 0" in msg or "must be finite" in msg)


def test_invalid_limit_types_and_coercion() -> None:
    with pytest.raises(TypeError, match="jerk"):
        SCurveLimits(jerk=True, accel=1.0, speed=1.0)
    with pytest.raises(TypeError, match="speed"):
        SCurveLimits(jerk=1.0, accel=1.0, speed="1")  # type: ignore[arg-type]
    lim = SCurveLimits(jerk=2, accel=3, speed=np.float32(0.5))  # type: ignore[arg-type]
    assert type(lim.jerk) is float and type(lim.speed) is float


def test_limits_are_declared_parameters() -> None:
    rows = {r["name"]: r for r in describe(SCurveLimits)}
    assert set(rows) == {"jerk", "accel", "speed"}
    assert [rows[k]["unit"] for k in ("jerk", "accel", "speed")] == ["m/s^3", "m/s^2", "m/s"]
    assert all(r["lo"] == 0.0 and r["lo_open"] for r in rows.values())


@pytest.mark.parametrize("field", ["start", "travel"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_invalid_start_or_travel(field: str, bad: float) -> None:
    kw = {"start": 0.0, "travel": 0.01, field: bad}
    with pytest.raises(ValueError, match=rf"SCurve\.{field}"):
        SCurve.plan(kw["start"], kw["travel"], mm_limits(5, 5, 5))


def test_plan_equals_constructor_and_is_frozen() -> None:
    lim, travel = table1(1)
    a = SCurve.plan(0.0, travel, lim)
    b = SCurve(0.0, travel, lim)
    assert a == b
    with pytest.raises(AttributeError):
        a.duration = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------- integration


@pytest.mark.parametrize("cond", [1, 2, 3, 4])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_numeric_integration_of_jerk(cond: int, direction: float) -> None:
    """Integrate the sampled jerk three times on a grid that contains every knot and compare.

    Jerk is taken at step midpoints (never on a knot), so acc is exact per step; vel and pos are
    trapezoid integrals of a linear (exact) and a quadratic integrand: the pos error is at most
    J T h^2 / 12 (<= 5e-11 m for Table 1 with h = 0.1 ms; measured 4e-12 to 8e-12 m).
    """
    limits, travel = table1(cond)
    start = 0.27
    s = SCurve.plan(start, direction * travel, limits)
    h_max = 1e-4
    pos_tol = limits.jerk * s.duration * h_max**2 / 12 + 1e-15
    tb = seg_bounds(s)
    n_steps = [max(1, round(d / h_max)) for d in s.segment_durations]
    grid = [np.linspace(tb[k], tb[k + 1], n_steps[k] + 1) for k in range(7)]
    t = np.unique(np.concatenate(grid))
    h = np.diff(t)
    jerk_mid = np.array([s.sample(float(x)).jerk for x in (t[:-1] + h / 2)])
    acc = np.concatenate([[0.0], np.cumsum(jerk_mid * h)])
    vel = np.concatenate([[0.0], np.cumsum((acc[:-1] + acc[1:]) / 2 * h)])
    pos = start + np.concatenate([[0.0], np.cumsum((vel[:-1] + vel[1:]) / 2 * h)])
    ref = np.array([[r.pos, r.vel, r.acc] for r in (s.sample(float(x)) for x in t[:-1])])
    assert np.max(np.abs(acc[:-1] - ref[:, 2])) < 1e-14
    assert np.max(np.abs(vel[:-1] - ref[:, 1])) < 1e-14
    assert np.max(np.abs(pos[:-1] - ref[:, 0])) < pos_tol
    # The integrated end state lands on the target at rest.
    assert abs(pos[-1] - s.end) < pos_tol
    assert abs(vel[-1]) < 1e-14 and abs(acc[-1]) < 1e-14


def test_coarse_uniform_euler_converges() -> None:
    """Plain Euler on a uniform grid that ignores the knots: error shrinks ~ h, ends near the target."""
    limits, travel = table1(3)
    s = SCurve.plan(0.0, travel, limits)
    errs = []
    for h in (1e-3, 1e-4):
        n = math.ceil(s.duration / h) + 1
        x = v = a = 0.0
        for i in range(n):
            j = s.sample(i * h).jerk
            x += v * h
            v += a * h
            a += j * h
        errs.append(abs(x - travel))
    assert errs[1] < 1e-4 * travel
    assert 5 < errs[0] / errs[1] < 20  # first order


# ---------------------------------------------------------------------------------------------- properties

_pos = st.floats(min_value=1e-3, max_value=10.0, allow_nan=False, allow_infinity=False)
_travel = st.one_of(
    st.floats(min_value=-2.0, max_value=2.0, allow_nan=False, allow_infinity=False),
    st.floats(min_value=1e-9, max_value=1e-5).flatmap(lambda x: st.sampled_from([x, -x])),
)


@settings(max_examples=250, deadline=None)
@given(jerk=_pos, accel=_pos, speed=st.floats(min_value=1e-3, max_value=2.0), travel=_travel,
       start=st.floats(min_value=-1.0, max_value=1.0))
def test_property_random_profiles(jerk: float, accel: float, speed: float, travel: float,
                                  start: float) -> None:
    lim = SCurveLimits(jerk, accel, speed)
    s = SCurve.plan(start, travel, lim)
    L = abs(travel)
    tj, ta, tj2, tv, tj3, ta2, tj4 = s.segment_durations
    assert tj == tj2 == tj3 == tj4 and ta == ta2
    assert min(s.segment_durations) >= 0.0
    assert s.duration == pytest.approx(sum(s.segment_durations), rel=1e-14, abs=1e-300)
    # Limits respected, and each limit is either reached or its plateau is absent (time-optimal shape).
    assert s.peak_speed <= speed * (1 + REL) and s.peak_accel <= accel * (1 + REL)
    if L > 0:
        assert tv == 0.0 or s.peak_speed == pytest.approx(speed, rel=REL)
        assert ta == 0.0 or s.peak_accel == pytest.approx(accel, rel=REL)
        # Distance identity of the symmetric profile: L = v_p (2 Tj + Ta + Tv).
        assert s.peak_speed * (2 * tj + ta + tv) == pytest.approx(L, rel=1e-10)
        assert s.peak_accel == pytest.approx(jerk * tj, rel=1e-12)
        assert s.peak_speed == pytest.approx(s.peak_accel * (tj + ta), rel=1e-12)
        if tv > 0 and speed * jerk >= accel**2:
            assert s.duration == pytest.approx(L / speed + speed / accel + accel / jerk, rel=1e-10)
    # End state exact, start at rest.
    assert s.sample(s.duration) == RefSample(start + travel, 0.0, 0.0, 0.0)
    assert s.sample(-1e-3) == RefSample(start, 0.0, 0.0, 0.0)
    # Bounds and monotonic position on a dense grid.
    sign = 1.0 if travel >= 0 else -1.0
    ts = np.linspace(0.0, s.duration, 801)
    pos = []
    out = [0.0] * 4
    for t in ts:
        s.sample_into(float(t), out)
        assert abs(out[1]) <= speed * (1 + REL) + 1e-300
        assert abs(out[2]) <= accel * (1 + REL) + 1e-300
        assert abs(out[3]) <= jerk
        pos.append(out[0])
    steps = np.diff(np.asarray(pos)) * sign
    slack = 8 * np.finfo(float).eps * (abs(start) + L)
    assert np.all(steps >= -slack)
    assert pos[-1] == pytest.approx(start + travel, rel=0, abs=slack + 1e-15)
    # Continuity at the knots, relative to the size of the motion.
    check_continuity(s, 1e-12 * max(1.0, L))
