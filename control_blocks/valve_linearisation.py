"""Valve linearisation: the inverse of a valve's identified flow curve, beside the deadband
compensation (the chain's command is the flow it wants, as a share of Qmax).

Beyond the seed: its controllers assume the ideal pressure-compensated valve Q = Qmax u once
the deadband is compensated (Paper A Eq. 8 and Eq. 34); on its laboratory crane the seed
met the real valve only through identified deadbands (Paper A Table 5) and adapted gains
(Paper B). This block undoes the rest of a measured flow curve, so gains tuned on the ideal
valve see it again."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence

from control_blocks.base import Block, Param
from control_blocks.validation import ParameterError, check_range


def _table(name: str, rows: Sequence[Sequence[float]]) -> tuple[tuple[float, ...], ...]:
    """(0, 0), the rows, (1, 1): strictly increasing commands in (0, 1), non-decreasing valve
    commands in [0, 1]."""
    if not rows:
        raise ParameterError(f"parameter {name!r} must have at least one [u, u_valve] row")
    us, vs = [0.0], [0.0]
    for i, row in enumerate(rows):
        if len(row) != 2:
            raise ParameterError(f"parameter {name}[{i}] must be [u, u_valve], got {row!r}")
        u = check_range(f"{name}[{i}][0]", row[0], 0.0, 1.0, lo_open=True, hi_open=True)
        v = check_range(f"{name}[{i}][1]", row[1], 0.0, 1.0)
        if u <= us[-1] or v < vs[-1]:
            raise ParameterError(
                f"parameter {name}[{i}]: u must increase and u_valve not decrease, got {row!r}"
            )
        us.append(u)
        vs.append(v)
    us.append(1.0)
    vs.append(1.0)
    return tuple(us), tuple(vs)


class ValveLinearisation(Block):
    """u_valve = T(|u|) sign(u): a piecewise-linear map, per direction, from the flow the chain
    asks for (u, a share of Qmax, as an ideal valve Q = Qmax u delivers it) to the command this
    valve needs for that flow, before the deadband compensation. ``table_out`` / ``table_in``:
    [u, u_valve] rows of an identification (runtime/experiments/swing.py, identify_valves and
    linearisation_table), joined by (0, 0) and (1, 1): the small-opening threshold a valve's
    play and friction leave is the first row's offset, reached with a ramp from 0 (no jump at
    u = 0, as the continuous deadband compensation has none); the flow curve's shape and the
    direction's gain are the rows' slopes. Stateless."""

    inputs = ("u",)
    outputs = ("u",)
    parameters = (Param("table_out", kind="numbers"), Param("table_in", kind="numbers"))

    def __init__(
        self, table_out: Sequence[Sequence[float]], table_in: Sequence[Sequence[float]]
    ) -> None:
        self._out = _table("table_out", table_out)
        self._in = _table("table_in", table_in)
        self.table_out = [list(r) for r in table_out]
        self.table_in = [list(r) for r in table_in]

    @staticmethod
    def _map(table: tuple[tuple[float, ...], ...], x: float) -> float:
        us, vs = table
        if x >= 1.0:
            return x  # saturated commands pass (the deadband compensation clamps)
        i = bisect_right(us, x) - 1
        return vs[i] + (vs[i + 1] - vs[i]) * (x - us[i]) / (us[i + 1] - us[i])

    def step(self, u: float) -> float:
        if u > 0.0:
            return self._map(self._out, u)
        if u < 0.0:
            return -self._map(self._in, -u)
        return 0.0
