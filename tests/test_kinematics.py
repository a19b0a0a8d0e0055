"""Crane kinematics as properties over the reachable workspace (stroke ranges from config)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st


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


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_forward_of_inverse_is_identity_over_the_workspace(crane, data):
    g = crane.geometry
    th_s, th_m, th_k, xt = data.draw(joint_strategy(crane))
    x, y, z = g.forward_3d(th_s, th_m, th_k, xt)
    radial, _ = g.forward_planar(th_m, th_k, xt)
    if radial < 0.3:  # tip over or behind the slew axis: theta_s is ambiguous there
        return
    s2, m2, k2 = g.inverse_3d(x, y, z, xt)
    assert g.forward_3d(s2, m2, k2, xt) == pytest.approx((x, y, z), abs=1e-9)
    # elbow-up: the solution found is the configuration we came from whenever that one is the
    # smaller knuckle angle of the two (Eq. 2.37)
    xp, zp = g.forward_planar(th_m, th_k, xt)
    m3, k3 = g.inverse_planar(xp, zp, xt)
    assert k3 <= th_k + 1e-9
    assert g.forward_planar(m3, k3, xt) == pytest.approx((xp, zp), abs=1e-9)


def test_planar_forward_matches_3d_at_zero_slew(geometry):
    xp, zp = geometry.forward_planar(0.4, -0.9, 2.0)
    x, y, z = geometry.forward_3d(0.0, 0.4, -0.9, 2.0)
    assert (x, y, z) == pytest.approx((xp, 0.0, zp))


def test_booms_horizontal_geometry(geometry):
    """theta_m = theta_k = 0: both booms horizontal (Fig. 2.8)."""
    x, z = geometry.forward_planar(0.0, 0.0, 0.0)
    assert x == pytest.approx(-0.25 + 2.4 + 2.429)
    assert z == pytest.approx(1.569 + 0.07 - 0.093)


def test_out_of_reach_point_raises(geometry):
    with pytest.raises(ValueError, match="out of reach"):
        geometry.inverse_planar(20.0, 0.0, 1.0)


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
