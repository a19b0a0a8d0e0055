import pytest

from control_blocks.feedback import PositionFeedforward
from control_blocks.validation import ParameterError


def test_eq_3_14_with_direction_dependent_feedforward():
    c = PositionFeedforward(kp=4.72, kff_out=30.16, kff_in=18.37)
    assert c.step(1.40, 0.02, 1.39) == pytest.approx(0.02 * 30.16 + 0.01 * 4.72)
    assert c.step(1.40, -0.02, 1.41) == pytest.approx(-0.02 * 18.37 - 0.01 * 4.72)
    assert c.step(1.40, 0.0, 1.40) == 0.0


def test_output_saturates_at_one():
    c = PositionFeedforward(kp=100.0, kff_out=30.0, kff_in=18.0)
    assert c.step(2.0, 0.1, 1.0) == 1.0
    assert c.step(0.0, -0.1, 1.0) == -1.0


def test_negative_gain_refused():
    with pytest.raises(ParameterError, match="'kp'"):
        PositionFeedforward(kp=-1.0, kff_out=1.0, kff_in=1.0)
