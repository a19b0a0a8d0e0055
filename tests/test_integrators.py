import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from control_blocks.integrators import (
    BackwardDifference,
    BackwardEulerIntegrator,
    ConditionalIntegrator,
)
from control_blocks.validation import ParameterError

TS = 0.01


@given(st.floats(-10, 10), st.floats(-5, 5), st.integers(1, 500))
def test_integrator_is_exact_on_ramps(rate, y0, n):
    """A constant input integrates to the exact ramp y0 + rate t (backward Euler is exact)."""
    integ = BackwardEulerIntegrator(TS, initial=y0, lower=-1e9, upper=1e9)
    for _ in range(n):
        y = integ.step(rate)
    assert y == pytest.approx(y0 + rate * n * TS, rel=1e-12, abs=1e-9)


def test_integrator_of_a_ramp_is_the_backward_euler_sum():
    integ = BackwardEulerIntegrator(TS)
    ys = [integ.step(k * TS) for k in range(1, 101)]
    k = np.arange(1, 101)
    assert np.allclose(ys, TS * TS * k * (k + 1) / 2, rtol=1e-12)


def test_integrator_limits_and_anti_windup():
    integ = BackwardEulerIntegrator(TS, initial=0.0, lower=-1.0, upper=1.0)
    for _ in range(1000):
        integ.step(10.0)
    assert integ.y == 1.0
    # No wind-up: the state leaves the limit as soon as the input reverses.
    assert integ.step(-10.0) == pytest.approx(0.9)
    integ.hold = True
    assert integ.step(-10.0) == pytest.approx(0.9)
    integ.reset()
    assert integ.y == 0.0


def test_conditional_integrator_stops_only_while_its_output_saturates_the_same_way():
    integ = ConditionalIntegrator(TS, u_limit=0.99)
    assert integ.step(1.0, 0.5) == pytest.approx(TS)  # valve not saturated: integrates
    assert integ.step(1.0, 1.0) == pytest.approx(TS)  # saturated, pushing further: holds
    assert integ.step(1.0, -1.0) == pytest.approx(2 * TS)  # saturated the other way
    assert integ.step(-1.0, 1.0) == pytest.approx(TS)  # back off a saturated valve: free
    assert integ.step(-1.0, -0.995) == pytest.approx(TS)  # at the limit, same way: holds
    with pytest.raises(ParameterError, match="'u_limit'"):
        ConditionalIntegrator(TS, u_limit=0.0)


def test_integrator_parameter_errors():
    with pytest.raises(ParameterError, match="'lower'"):
        BackwardEulerIntegrator(TS, lower=1.0, upper=0.0)
    with pytest.raises(ParameterError, match="'initial'"):
        BackwardEulerIntegrator(TS, initial=5.0, lower=0.0, upper=1.0)


@given(st.floats(-1, 1), st.floats(-3, 3))
def test_differentiator_is_exact_on_ramps(v, x0):
    d = BackwardDifference(TS)
    out = [d.step(x0 + v * k * TS) for k in range(20)]
    assert out[0] == 0.0
    assert np.allclose(out[1:], v, atol=1e-9)


def test_differentiator_low_pass_converges_to_the_slope_and_smooths_noise():
    rng = np.random.default_rng(1)
    x = 0.05 * np.arange(2000) * TS + rng.normal(0, 1e-4, 2000)
    raw, smooth = BackwardDifference(TS), BackwardDifference(TS, wf=10.0)
    r = np.array([raw.step(v) for v in x])[500:]
    s = np.array([smooth.step(v) for v in x])[500:]
    assert np.mean(s) == pytest.approx(0.05, abs=1e-3)
    assert np.std(s) < 0.3 * np.std(r)


def test_leaky_integrator_settles_at_tau_times_the_input_and_leaks_back():
    """dy/dt = u - y/tau: a step of u settles at u tau with the time constant tau, and the state
    decays back to zero when u goes to zero (the anti-swing position offset, 3D configs)."""
    tau = 3.0
    integ = BackwardEulerIntegrator(TS, leak_tc=tau)
    ys = np.array([integ.step(0.01) for _ in range(3000)])  # 30 s = 10 tau
    assert ys[-1] == pytest.approx(0.01 * tau, rel=1e-4)
    k63 = int(np.argmax(ys >= (1 - np.exp(-1)) * 0.01 * tau))  # one time constant
    assert k63 * TS == pytest.approx(tau, rel=0.01)
    for _ in range(300):  # one tau of zero input: back to 1/e
        y = integ.step(0.0)
    assert y == pytest.approx(0.01 * tau * np.exp(-1), rel=0.01)
    with pytest.raises(ParameterError, match="'leak_tc'"):
        BackwardEulerIntegrator(TS, leak_tc=0.0)
