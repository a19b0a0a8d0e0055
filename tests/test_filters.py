"""The filters against their analytic transfer functions, gain and phase, at several frequencies.

Each discrete filter is driven by a sine until steady state; its gain and phase (by projection
on sin/cos over whole periods) must equal its backward-Euler transfer function H(z) at
z = exp(j w Ts) to 1e-6, and the continuous prototype the seed writes within 5 % in gain and
0.05 rad in phase for w Ts <= 0.05 (the band-pass: 10 %, 0.1 rad for w Ts <= 0.1), since
the discretisation error grows with w Ts.
"""

import cmath
import math

import numpy as np
import pytest

from control_blocks.filters import AdaptiveBandPass, HighPass, LowPass
from control_blocks.validation import ParameterError

TS = 0.01


def measure(step, w, settle_s=100.0):
    n_per = round(2 * math.pi / w / TS)
    w = 2 * math.pi / (n_per * TS)  # whole number of samples per period
    periods = max(40, math.ceil(settle_s / (n_per * TS)))  # start-up transient < 1e-12
    n = n_per * periods
    k = np.arange(n)
    x = np.sin(w * k * TS)
    y = np.array([step(v) for v in x])
    tail = slice(n - n_per * 10, n)  # steady state: last 10 periods
    s, c = np.sin(w * k[tail] * TS), np.cos(w * k[tail] * TS)
    a = 2 * np.mean(y[tail] * s)
    b = 2 * np.mean(y[tail] * c)
    return w, complex(a, b)  # y = |H| sin(w t + phi): a = |H| cos phi, b = |H| sin phi


def h_discrete_hp(alpha, w):
    z = cmath.exp(1j * w * TS)
    return alpha * (1 - 1 / z) / (1 - alpha / z)


def h_discrete_lp(alpha, w):
    z = cmath.exp(1j * w * TS)
    return (1 - alpha) / (1 - alpha / z)


@pytest.mark.parametrize("w", [0.2, 1.0, 3.0, 10.0])
def test_high_pass_time_constant_form(w):
    f = HighPass(TS, tf=3.0)  # Paper C: Tf = 3 s against IMU drift
    w, h = measure(f.step, w)
    assert h == pytest.approx(h_discrete_hp(3.0 / 3.01, w), abs=1e-6)
    hc = 1j * w / (1j * w + 1 / 3.0)
    if w * TS <= 0.05:
        assert abs(h) == pytest.approx(abs(hc), rel=0.05)
        assert cmath.phase(h) == pytest.approx(cmath.phase(hc), abs=0.05)


@pytest.mark.parametrize("w", [0.5, 2.0, 5.0, 20.0])
def test_high_pass_frequency_form_equals_time_constant_form(w):
    a, b = HighPass(TS, wf=2.0), HighPass(TS, tf=0.5)
    assert a.alpha == pytest.approx(b.alpha)
    w, h = measure(a.step, w)
    assert h == pytest.approx(h_discrete_hp(1 / (1 + 2.0 * TS), w), abs=1e-6)


@pytest.mark.parametrize("w", [0.5, 2.0, 5.0, 20.0])
def test_low_pass(w):
    f = LowPass(TS, wf=5.0)
    w, h = measure(f.step, w)
    assert h == pytest.approx(h_discrete_lp(1 / (1 + 5.0 * TS), w), abs=1e-6)
    hc = 5.0 / (1j * w + 5.0)
    if w * TS <= 0.05:
        assert abs(h) == pytest.approx(abs(hc), rel=0.05)
        assert cmath.phase(h) == pytest.approx(cmath.phase(hc), abs=0.05)


@pytest.mark.parametrize("wf", [1.0, 6.0, 9.0])
@pytest.mark.parametrize("ratio", [0.3, 1.0, 3.0])
def test_band_pass_matches_paper_f_eq55(wf, ratio):
    f = AdaptiveBandPass(TS)
    w, h = measure(lambda x: f.step(x, wf), wf * ratio)
    alpha = 1 / (1 + wf * TS)
    expected = 2 * h_discrete_hp(alpha, w) * h_discrete_lp(alpha, w)
    assert h == pytest.approx(expected, abs=1e-6)
    s = 1j * w
    hc = 2 * s * wf / (s * s + 2 * s * wf + wf * wf)
    if w * TS <= 0.1:  # the continuous prototype holds where w Ts is small
        assert abs(h) == pytest.approx(abs(hc), rel=0.1)
        assert cmath.phase(h) == pytest.approx(cmath.phase(hc), abs=0.1)


def test_band_pass_follows_a_centre_frequency_that_changes_every_tick():
    """With wf swept slowly, the output at the current wf keeps unit gain (within 10 %)."""
    f = AdaptiveBandPass(TS)
    t = np.arange(0, 60, TS)
    wf = 6.0 + 3.0 * t / t[-1]  # 6 -> 9 rad/s, as the telescope retracts (Eq. 3.57)
    phase = np.cumsum(wf) * TS
    x = np.sin(phase)
    y = np.array([f.step(xi, wi) for xi, wi in zip(x, wf, strict=True)])
    late = t > 10
    assert np.sqrt(np.mean(y[late] ** 2)) == pytest.approx(np.sqrt(0.5), rel=0.1)


def test_high_pass_removes_a_constant_offset_without_a_start_spike():
    f = HighPass(TS, tf=3.0)
    ys = [f.step(0.02) for _ in range(100)]  # the 0.02 rad IMU drift of Paper C
    assert max(abs(y) for y in ys) == 0.0


def test_filter_parameter_errors():
    with pytest.raises(ParameterError, match="'tf'"):
        HighPass(TS, tf=-1.0)
    with pytest.raises(ValueError, match="exactly one"):
        HighPass(TS, tf=1.0, wf=1.0)
    with pytest.raises(ParameterError, match="'ts'"):
        LowPass(0.0, wf=1.0)
