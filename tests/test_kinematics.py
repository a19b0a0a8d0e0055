"""Crane kinematics as properties over the reachable workspace (stroke ranges from config)."""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control_blocks.kinematics import Unreachable


def joint_strategy(crane):
    g = crane.geometry
    m_lo, m_hi = g.main.theta_range
    k_lo, k_hi = g.knuckle.theta_range
    t = crane.actuators["telescope"]
    s = crane.actuators["slew"]
    return st.tuples(
        st.floats(s.lower, s.upper),
        st.floats(m_lo, m_hi),
        st.floats(k_lo, k_hi),
        st.floats(t.lower, t.upper),
    )


# Inverse kinematics. Poses are drawn uniformly over the cylinder strokes (slew, main, knuckle,
# telescope), sent through the forward kinematics and back. Tolerance of the round trip: 1e-8 m
# of cylinder and 1e-8 rad of slew (measured worst 2.4e-10 m over 100,000 poses).
ROUND_TRIP_TOL = 1e-8
AXES = ("slew", "main", "knuckle", "telescope")


def uniform_poses(crane, rng, n, knuckle=None):
    """n actuator poses (slew, x_m, x_k, x_t) uniform over the strokes; x_k over ``knuckle``
    (a (lo, hi) range of cylinder length) when given."""
    lo = [crane.actuators[a].lower for a in AXES]
    hi = [crane.actuators[a].upper for a in AXES]
    if knuckle is not None:
        lo[2], hi[2] = knuckle
    return rng.uniform(lo, hi, size=(n, 4))


def in_strokes(crane, th_s, th_m, th_k):
    """The actuator pose of joint angles, asserting each is within its stroke."""
    g, slew = crane.geometry, crane.actuators["slew"]
    assert slew.lower <= th_s <= slew.upper
    return th_s, g.main.x_exact(th_m), g.knuckle.x_exact(th_k)  # x_exact refuses outside


def test_round_trip_over_the_strokes_returns_the_same_strokes(crane):
    """Half the poses over the whole strokes, half with the knuckle from 0.05 rad below the
    stretched-out angle atan2(B, A) to the end of its stroke (0.31 rad), where the old inverse
    returned the other elbow (8.9 % of all poses) or a pose outside the strokes (0.6 %)."""
    g = crane.geometry
    rng = np.random.default_rng(12)
    near_line = (g.knuckle.x_exact(g.elbow_angle(0.0) - 0.05), g.knuckle.x_max)
    poses = np.vstack(
        [uniform_poses(crane, rng, 1000), uniform_poses(crane, rng, 1000, knuckle=near_line)]
    )
    above = behind = 0
    for s, xm, xk, xt in poses:
        pose = (s, g.main.theta(xm), g.knuckle.theta(xk))
        above += pose[2] > g.elbow_angle(xt)
        behind += g.forward_planar(*pose[1:], xt)[0] < 0
        tip = g.forward_3d(*pose, xt)
        # given the current pose, the inverse returns it: the strokes we came from
        back = in_strokes(crane, *g.inverse_3d(*tip, xt, near=pose))
        assert back == pytest.approx((s, xm, xk), abs=ROUND_TRIP_TOL)
        m, k = g.inverse_planar(*g.forward_planar(*pose[1:], xt), xt, near=pose[1:])
        assert (g.main.x_exact(m), g.knuckle.x_exact(k)) == pytest.approx(
            (xm, xk), abs=ROUND_TRIP_TOL
        )
        # without it, a pose within the strokes that reaches the same tip
        guess = g.inverse_3d(*tip, xt)
        in_strokes(crane, *guess)
        assert g.forward_3d(*guess, xt) == pytest.approx(tip, abs=1e-9)
    assert above > 900 and behind > 100  # the draw covers elbow-down and behind the slew axis


def test_corners_of_the_strokes_round_trip(crane):
    """Every stroke at an end (a solved angle a rounding error outside is taken as the end)."""
    g = crane.geometry
    ends = [(crane.actuators[a].lower, crane.actuators[a].upper) for a in AXES]
    for s in ends[0]:
        for xm in ends[1]:
            for xk in ends[2]:
                for xt in ends[3]:
                    pose = (s, g.main.theta(xm), g.knuckle.theta(xk))
                    tip = g.forward_3d(*pose, xt)
                    back = in_strokes(crane, *g.inverse_3d(*tip, xt, near=pose))
                    assert back == pytest.approx((s, xm, xk), abs=ROUND_TRIP_TOL)


def test_the_only_branch_within_the_strokes_is_chosen(geometry):
    """Knuckle at its stroke end, above atan2(B, A): the elbow-up mirror needs the main angle
    about 0.3 rad past its stroke, so elbow-down is the one answer, with or without ``near``
    (the old inverse returned the mirror, outside the main stroke)."""
    g = geometry
    th_m, th_k, xt = g.main.theta_range[1] - 0.01, g.knuckle.theta_range[1], 2.0
    assert th_k > g.elbow_angle(xt)
    tip = g.forward_planar(th_m, th_k, xt)
    assert g.planar_solutions(*tip, xt) == [pytest.approx((th_m, th_k), abs=1e-9)]
    assert g.inverse_planar(*tip, xt) == pytest.approx((th_m, th_k), abs=1e-9)


def test_both_elbows_within_the_strokes_are_both_offered(geometry):
    """Knuckle at 0.25 rad, main at 0.5 rad: the elbow-up mirror is within the strokes too.
    Elbow-up comes first (the seed's Eq. 2.37); ``near`` picks the pose the caller is at."""
    g, xt = geometry, 2.0
    pose = (0.5, 0.25)
    tip = g.forward_planar(*pose, xt)
    up, down = g.planar_solutions(*tip, xt)
    assert up[1] < g.elbow_angle(xt) < down[1]
    assert down == pytest.approx(pose, abs=1e-9)
    assert g.forward_planar(*up, xt) == pytest.approx(tip, abs=1e-9)
    assert g.inverse_planar(*tip, xt) == up
    assert g.inverse_planar(*tip, xt, near=(0.45, 0.2)) == down
    assert g.inverse_3d(tip[0], 0.0, tip[1], xt, near=(0.0, 0.45, 0.2)) == pytest.approx(
        (0.0, *pose), abs=1e-9
    )


def test_targets_are_refused_or_reached_within_the_strokes(crane):
    """Seeded random targets in a box around the crane, inside and outside the workspace: each
    is refused with Unreachable or answered with a pose within the strokes that reaches it."""
    g = crane.geometry
    rng = np.random.default_rng(7)
    tel = crane.actuators["telescope"]
    refused = reached = 0
    for x, y, z, xt in rng.uniform((-10, -10, -6, tel.lower), (10, 10, 11, tel.upper), (3000, 4)):
        try:
            solution = g.inverse_3d(x, y, z, xt)
        except Unreachable as exc:
            assert "out of reach" in str(exc)
            refused += 1
            continue
        in_strokes(crane, *solution)
        assert g.forward_3d(*solution, xt) == pytest.approx((x, y, z), abs=1e-9)
        reached += 1
    assert refused > 300 and reached > 300  # both outcomes are exercised


def test_refusal_names_the_stroke_and_the_excess(crane):
    g, xt = crane.geometry, 2.0
    m_hi = g.main.theta_range[1]
    k_lo = g.knuckle.theta_range[0]
    with pytest.raises(Unreachable) as main_beyond:
        g.inverse_3d(*g.forward_3d(0.2, m_hi + 0.1, -1.0, xt), xt)
    text = str(main_beyond.value)
    assert "main angle" in text and "0.1 rad above the main stroke" in text
    assert re.search(r"about \d+ mm of cylinder beyond its 1\.81 m end", text)
    with pytest.raises(Unreachable, match=r"0\.05 rad below the knuckle stroke"):
        g.inverse_planar(*g.forward_planar(1.0, k_lo - 0.05, xt), xt)
    # in front the slew would be 2 rad (its stroke ends at 1.6), behind the booms cannot lean
    with pytest.raises(Unreachable, match=r"slew angle 2 rad is 0\.4 rad above the slew stroke"):
        g.inverse_3d(6 * math.cos(2.0), 6 * math.sin(2.0), 2.0, xt)


def test_out_of_reach_point_raises(geometry):
    with pytest.raises(Unreachable, match="out of reach: the booms span"):
        geometry.inverse_planar(20.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="out of reach"):  # callers catching ValueError still do
        geometry.inverse_3d(0.0, 20.0, 0.0, 1.0)


def test_tip_on_the_slew_axis_is_refused(geometry):
    with pytest.raises(Unreachable, match="slew angle is undetermined"):
        geometry.inverse_3d(0.0, 0.0, 3.0, 2.0)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_forward_of_inverse_is_identity_over_the_workspace(crane, data):
    g = crane.geometry
    th_s, th_m, th_k, xt = data.draw(joint_strategy(crane))
    x, y, z = g.forward_3d(th_s, th_m, th_k, xt)
    if math.hypot(x, y) < 1e-6:  # on the slew axis: refused, tested above
        return
    s2, m2, k2 = g.inverse_3d(x, y, z, xt, near=(th_s, th_m, th_k))
    assert (s2, m2, k2) == pytest.approx((th_s, th_m, th_k), abs=1e-7)


def test_planar_forward_matches_3d_at_zero_slew(geometry):
    xp, zp = geometry.forward_planar(0.4, -0.9, 2.0)
    x, y, z = geometry.forward_3d(0.0, 0.4, -0.9, 2.0)
    assert (x, y, z) == pytest.approx((xp, 0.0, zp))


def test_booms_horizontal_geometry(geometry):
    """theta_m = theta_k = 0: both booms horizontal (Fig. 2.8)."""
    x, z = geometry.forward_planar(0.0, 0.0, 0.0)
    assert x == pytest.approx(-0.25 + 2.4 + 2.429)
    assert z == pytest.approx(1.569 + 0.07 - 0.093)


@pytest.mark.parametrize("joint", ["main", "knuckle"])
def test_exact_inverse_actuator_kinematics_round_trip(geometry, joint):
    lk = getattr(geometry, joint)
    for x in np.linspace(lk.x_min, lk.x_max, 101):
        assert lk.x_exact(lk.theta(x)) == pytest.approx(x, abs=1e-10)


# Bound on the seed's Table 2.5 polynomial against the exact inverse over each stroke, as
# measured: main 0.29 mm, knuckle 0.65 mm (stroke ranges of config/crane_hmf2020k4.yaml).
POLY_BOUND_M = {"main": 0.5e-3, "knuckle": 1.0e-3}


@pytest.mark.parametrize("joint", ["main", "knuckle"])
def test_polynomial_inverse_error_is_bounded_over_the_stroke(geometry, joint):
    lk = getattr(geometry, joint)
    lo, hi = lk.theta_range
    errs = [abs(lk.x_poly(th) - lk.x_exact(th)) for th in np.linspace(lo, hi, 400)]
    assert max(errs) < POLY_BOUND_M[joint]
    assert max(errs) > 1e-6  # it is a fit, not the exact inverse: the test sees the difference


@pytest.mark.parametrize("joint", ["main", "knuckle"])
def test_theta_dagger_against_numerical_derivative(geometry, joint):
    lk = getattr(geometry, joint)
    h = 1e-6
    for x in np.linspace(lk.x_min + 1e-3, lk.x_max - 1e-3, 50):
        numeric = (lk.theta(x + h) - lk.theta(x - h)) / (2 * h)
        assert lk.dtheta_dx(x) == pytest.approx(numeric, rel=1e-6)
        assert lk.theta_dagger(x) == pytest.approx(1 / numeric, rel=1e-6)


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_jacobian_against_finite_differences_and_its_inverse(crane, data):
    g = crane.geometry
    q = np.array(data.draw(joint_strategy(crane)))
    jac = g.jacobian_3d(*q)
    h = 1e-6
    numeric = np.zeros((3, 3))
    for j in range(3):
        dq = np.zeros(4)
        dq[j] = h
        numeric[:, j] = (np.array(g.forward_3d(*(q + dq))) - np.array(g.forward_3d(*(q - dq)))) / (
            2 * h
        )
    assert np.allclose(jac, numeric, atol=1e-7)
    if abs(np.linalg.det(jac)) < 1e-3:  # singular configuration: no inverse to compare
        return
    inv = g.inverse_jacobian_3d(*q)
    assert np.allclose(inv @ jac, np.eye(3), atol=1e-8)


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_scalar_joint_rates_solve_the_jacobian(crane, data):
    g = crane.geometry
    q = data.draw(joint_strategy(crane))
    v = np.array(data.draw(st.tuples(*[st.floats(-1, 1)] * 3)))
    jac = g.jacobian_3d(*q)
    if abs(np.linalg.det(jac)) < 1e-3:
        return
    assert np.allclose(g.joint_rates(*q[:3], *v, q[3]), np.linalg.solve(jac, v), atol=1e-8)
