"""Properties of the trapezoidal path generator (Eq. 3.4-3.13) over random paths."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control_blocks.path_generator import PathError, PathState, TrapezoidalPathGenerator

TS = 0.01
AXES = ("slew", "main", "knuckle")


@pytest.fixture(scope="module")
def limits(crane):
    return crane.axes(AXES)


def make(limits):
    return TrapezoidalPathGenerator(TS, limits, u_threshold=0.8)


def points_strategy(crane, n_max=4):
    def point():
        return st.tuples(
            *[st.floats(crane.actuators[a].lower, crane.actuators[a].upper) for a in AXES]
        )

    return st.lists(point(), min_size=1, max_size=n_max)


def run(gen, start, points, speeds=None):
    gen.start(points, start=start, speeds=speeds)
    xs, vs, segs = [], [], []
    for _ in range(200_000):
        out = gen.step(*start)
        xs.append(out[:3])
        vs.append(out[3:])
        segs.append(gen.segment_index)
        if gen.state is PathState.IDLE:
            break
    return np.array(xs), np.array(vs), np.array(segs)


def start_of(crane):
    return [0.0, 1.3, 1.9]


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_limits_synchronisation_sign_and_integral(crane, limits, data):
    points = data.draw(points_strategy(crane))
    gen = make(limits)
    start = start_of(crane)
    segments = gen.plan(start, points)
    x, v, seg = run(gen, start, points)

    # Never exceeds its velocity and acceleration limits (with u_threshold applied).
    for i in range(3):
        vmax = max(gen.v_limit(i, 1), gen.v_limit(i, -1))
        amax = max(gen.a_limit(i, 1), gen.a_limit(i, -1))
        assert np.max(np.abs(v[:, i])) <= vmax * (1 + 1e-9)
        assert np.max(np.abs(np.diff(v[:, i]))) <= amax * TS * (1 + 1e-6)

    # Ends exactly on the last point, at rest.
    assert np.allclose(x[-1], points[-1], atol=1e-12)
    assert np.all(v[-1] == 0.0)

    # Within a segment the velocity never changes sign, and points are reached together.
    for k, s in enumerate(segments):
        in_seg = seg == k
        for i in range(3):
            vi = v[in_seg, i]
            assert np.all(vi * s.direction[i] >= -1e-15)
        # every actuator with motion uses the whole common time T~ (finishes together)
        for i in range(3):
            if s.v_hat[i] > 0:
                assert s.v_hat[i] * (s.duration - s.t_ramp[i]) == pytest.approx(
                    abs(s.target[i] - s.start[i]), rel=1e-9
                )

    # x_ref is the integral of v_ref: per-tick increments equal the trapezoid rule within the
    # error of a kink inside one tick (<= amax Ts^2 / 2).
    for i in range(3):
        amax = max(gen.a_limit(i, 1), gen.a_limit(i, -1))
        dx = np.diff(x[:, i])
        trap = 0.5 * (v[1:, i] + v[:-1, i]) * TS
        # segment switches land exactly on the point; allow the same bound there
        assert np.max(np.abs(dx - trap)) <= amax * TS * TS + 1e-12


def test_all_actuators_finish_each_segment_together(crane, limits):
    gen = make(limits)
    start = start_of(crane)
    pts = [[0.5, 1.45, 1.75]]
    _, v, _ = run(gen, start, pts)
    # the last tick at which each actuator still moves is the same
    last_moving = [np.max(np.nonzero(np.abs(v[:, i]) > 0)[0]) for i in range(3)]
    assert max(last_moving) - min(last_moving) <= 1


def test_triangular_case(crane, limits):
    """A distance shorter than Tr vmax gives a triangle with peak sqrt(dx amax)."""
    gen = make(limits)
    start = start_of(crane)
    dx = 0.005  # m on main, far below Tr vmax = 1.5 s * 0.0256 m/s
    seg = gen.plan_segment(start, [0.0, 1.3 + dx, 1.9])
    a = gen.a_limit(1, 1)
    assert seg.t_ramp[1] == pytest.approx(seg.duration / 2)
    assert seg.duration == pytest.approx(2 * math.sqrt(dx / a))
    x, v, _ = run(gen, start, [[0.0, 1.3 + dx, 1.9]])
    assert np.max(v[:, 1]) == pytest.approx(math.sqrt(dx * a), rel=0.02)
    assert x[-1, 1] == pytest.approx(1.3 + dx)


def test_trapezoid_reaches_u_threshold_speed_on_the_limiting_actuator(crane, limits):
    gen = make(limits)
    _, v, _ = run(gen, start_of(crane), [[1.0, 1.3, 1.9]])  # slew only, 1 rad
    assert np.max(v[:, 0]) == pytest.approx(0.8 * 0.1)


def test_speed_scaling_slows_a_segment(crane, limits):
    gen = make(limits)
    full = gen.plan_segment([0, 1.3, 1.9], [0.5, 1.4, 1.8])
    half = gen.plan_segment([0, 1.3, 1.9], [0.5, 1.4, 1.8], speed=0.5)
    # slew limits (0.5 rad at 0.08 rad/s): plateau speed halves, ramps stay Tr = 6 / wn
    assert half.v_hat[0] == pytest.approx(0.5 * full.v_hat[0])
    assert half.t_ramp == full.t_ramp
    assert half.duration == pytest.approx(0.5 / 0.04 + 6.0)


def test_controlled_stop_ramps_down_within_amax(crane, limits):
    gen = make(limits)
    start = start_of(crane)
    gen.start([[1.0, 1.6, 1.5]], start=start)
    for _ in range(800):  # into the constant-velocity part
        out = gen.step(*start)
    v_before = list(out[3:])
    assert any(abs(vb) > 0 for vb in v_before)
    gen.stop()
    assert gen.state is PathState.STOPPING
    vs = [v_before]
    while gen.state is not PathState.IDLE:
        vs.append(list(gen.step(*start)[3:]))
    vs = np.array(vs)
    for i in range(3):
        amax = max(gen.a_limit(i, 1), gen.a_limit(i, -1))
        assert np.max(np.abs(np.diff(vs[:, i]))) <= amax * TS * (1 + 1e-6)
        assert np.all(vs[:, i] * np.sign(v_before[i]) >= -1e-15)  # no reversal
    assert np.all(vs[-1] == 0.0)
    held = list(gen.step(*start)[:3])
    assert held == list(gen.step(*start)[:3])  # holds its reference afterwards


def test_progress_and_remaining_time(crane, limits):
    gen = make(limits)
    start = start_of(crane)
    segs = gen.start([[0.5, 1.45, 1.75], [0.0, 1.3, 1.9]], start=start)
    total = sum(s.duration for s in segs)
    gen.step(*start)
    assert gen.remaining_s == pytest.approx(total)
    for _ in range(round(total / TS / 2)):
        gen.step(*start)
    assert gen.progress == pytest.approx(0.5, abs=0.01)
    assert gen.remaining_s == pytest.approx(total / 2, abs=0.02)


def test_point_outside_limits_is_refused_without_state_change(crane, limits):
    gen = make(limits)
    start = start_of(crane)
    with pytest.raises(PathError, match=r"point 1: main = 2.5 is above its limit 1.81"):
        gen.start([[0.1, 1.4, 1.8], [0.1, 2.5, 1.8]], start=start)
    assert gen.state is PathState.IDLE and gen.tracking_measured
    with pytest.raises(PathError, match=r"point 0: knuckle = 0\.5 is below"):
        gen.plan(start, [[0.0, 1.4, 0.5]])


def test_start_while_running_is_refused(crane, limits):
    gen = make(limits)
    gen.start([[0.5, 1.45, 1.75]], start=start_of(crane))
    with pytest.raises(PathError, match="while running"):
        gen.start([[0.0, 1.3, 1.9]])
