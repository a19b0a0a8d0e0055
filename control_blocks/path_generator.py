"""Trapezoidal point-to-point path generator in actuator space for N actuators.

Implements Eq. 3.4-3.13 of the thesis (Paper A Eq. 18-28), with the velocity limit scaled by
u_threshold (Paper A Eq. 9) and the acceleration limit from the natural-frequency rule
amax = wn vmax / 6 (Eq. 3.3), so every ramp lasts Tr = 6 / wn:

  dx_i  = |x_i,list - x_i|                                   (3.4)
  Tr_i  = v_i,max / a_i,max,   T_i = (dx_i + Tr_i v_i,max) / v_i,max      (3.5, 3.6)
  T^_i  = 2 sqrt(dx_i / a_i,max), T^r_i = T^_i / 2   if Tr_i > T_i / 2 (triangular)   (3.7, 3.8)
  T~    = max_i T^_i                                         (3.9)  all actuators finish together
  v^_i  = dx_i / (T~ - T^r_i)                                (3.10)
  v~_i(t) trapezoid with ramps T^r_i and plateau v^_i       (3.11)
  v_ref = v~ sign(x_list - x),  x_ref = x_start + integral of v_ref       (3.12, 3.13)

The position reference is the exact integral of the piecewise-linear velocity reference, so a
segment ends exactly on its point. Time is counted in ticks of the fixed sample time, never read
from a clock. A controlled stop ramps every actuator's velocity to zero at no more than its
acceleration limit, all reaching zero together; then the generator holds its reference.
The whole planned path and where the generator is on it is its state (``PathGeneratorState``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from control_blocks.base import Block, Param
from control_blocks.validation import ParameterError, check_positive, check_range, check_sample_time

# Limits on what a path may ask of the generator (runtime/core/paths.py refuses a file beyond them
# naming the key; these checks guard every other way in). start() plans every segment inside
# one control tick, so its cost grows with the number of points: with MAX_POINTS points on 3
# actuators it takes median 0.31-0.34 ms, p99 0.41-0.45 ms (one run with a host stall: 5 ms) on
# the 2-core dev VM, `python -m runtime.core.paths`; 4e5 points took 2.7 s.
MAX_POINTS = 64
# Below 5 % of the rated speed the feedforward command kff v is under 4 % of the valve span
# (main out-stroke: 30.16 s/m x 1.3 mm/s), little against the deadband compensation and the
# feedback, and the slowest full stroke (telescope, 3.5 m at 0.05 x 0.8 x 0.1 m/s) takes 15 min.
MIN_SPEED = 0.05
# The longest path start() plans; the simulated runs stop at 1 h as well. 64 full-stroke
# segments at full speed take at most about 2950 s, so it bites on slowed paths only.
MAX_DURATION_S = 3600.0


class PathError(ValueError):
    """A path cannot be run: a point outside an actuator's limits, or a malformed point."""


@dataclass(frozen=True)
class AxisLimits:
    """One actuator of the path generator (slew in rad, cylinders in m)."""

    name: str
    lower: float
    upper: float
    vmax_out: float
    vmax_in: float
    wn: float

    def __post_init__(self) -> None:
        check_positive(f"{self.name}.vmax_out", self.vmax_out)
        check_positive(f"{self.name}.vmax_in", self.vmax_in)
        check_positive(f"{self.name}.wn", self.wn)
        if not self.lower < self.upper:
            raise ParameterError(
                f"parameter '{self.name}.lower' ({self.lower}) must be below "
                f"'{self.name}.upper' ({self.upper})"
            )


@dataclass(frozen=True)
class Segment:
    """One planned segment: all actuators move from ``start`` to ``target`` in ``duration`` s."""

    start: tuple[float, ...]
    target: tuple[float, ...]
    direction: tuple[float, ...]  # +1, -1 or 0 per actuator
    v_hat: tuple[float, ...]  # plateau speed per actuator (>= 0), Eq. 3.10
    t_ramp: tuple[float, ...]  # corrected ramp time per actuator, Eq. 3.8
    duration: float  # common total time T~, Eq. 3.9


class PathState(Enum):
    IDLE = "idle"  # holding the reference (the last point, or the measured position)
    RUNNING = "running"
    STOPPING = "stopping"


@dataclass(frozen=True)
class PathGeneratorState:
    """Everything the generator's next outputs depend on: the planned path and the phase."""

    mode: PathState
    segments: tuple[Segment, ...]
    seg_index: int
    t: float  # time within the segment (RUNNING) or since the stop began (STOPPING)
    elapsed_s: float
    total_s: float
    track_measured: bool
    stop_v0: tuple[float, ...]
    stop_x0: tuple[float, ...]
    stop_decel: tuple[float, ...]
    stop_duration: float
    out: tuple[float, ...]  # the last references: held while IDLE, the start of a stop


class TrapezoidalPathGenerator(Block):
    """Point-to-point trapezoidal references for N actuators; see the module docstring.

    Ports: inputs ``x_<axis>`` (measured positions, used as the start of a new path and as the
    held reference before any path ran); outputs ``x_ref_<axis>`` then ``v_ref_<axis>``.
    """

    parameters = (Param("axes", kind="names"), Param("u_threshold", 0.0, 1.0, lo_open=True))

    def __init__(self, ts: float, axes: Sequence[AxisLimits], u_threshold: float = 0.8) -> None:
        self.ts = check_sample_time(ts)
        if not axes:
            raise ParameterError("parameter 'axes' must name at least one actuator")
        names = [a.name for a in axes]
        if len(set(names)) != len(names):
            raise ParameterError(f"parameter 'axes' has duplicate names: {names}")
        self.axes = tuple(axes)
        self.u_threshold = self.check("u_threshold", u_threshold)
        self.n = len(axes)
        self.inputs = tuple(f"x_{a.name}" for a in axes)
        self.outputs = tuple(f"x_ref_{a.name}" for a in axes) + tuple(
            f"v_ref_{a.name}" for a in axes
        )
        self._out = [0.0] * (2 * self.n)
        self.reset()

    # ---- limits ----
    def v_limit(self, i: int, direction: float) -> float:
        """Largest reference speed of actuator i in a direction (u_threshold applied, Eq. 9)."""
        a = self.axes[i]
        return self.u_threshold * (a.vmax_out if direction > 0 else a.vmax_in)

    def a_limit(self, i: int, direction: float) -> float:
        """Largest reference acceleration of actuator i, amax = wn vmax / 6 (Eq. 3.3)."""
        return self.axes[i].wn * self.v_limit(i, direction) / 6.0

    # ---- planning (pure) ------------------------------------------------------------------
    def check_point(self, index: int, point: Sequence[float]) -> None:
        """Raise PathError naming the point, the actuator and the limit it violates."""
        if len(point) != self.n:
            raise PathError(f"point {index}: expected {self.n} values, got {len(point)}")
        for a, value in zip(self.axes, point, strict=True):
            v = float(value)
            if not math.isfinite(v):
                raise PathError(f"point {index}: {a.name} = {value!r} is not a finite number")
            if v < a.lower:
                raise PathError(f"point {index}: {a.name} = {v:g} is below its limit {a.lower:g}")
            if v > a.upper:
                raise PathError(f"point {index}: {a.name} = {v:g} is above its limit {a.upper:g}")

    def plan_segment(
        self, start: Sequence[float], target: Sequence[float], speed: float = 1.0
    ) -> Segment:
        """Eq. 3.4-3.10 for one segment; ``speed`` in [MIN_SPEED, 1] scales every velocity limit."""
        check_range("speed", speed, MIN_SPEED, 1.0)
        t_hat, t_ramp, dxs, dirs = [], [], [], []
        for i in range(self.n):
            delta = float(target[i]) - float(start[i])
            direction = 1.0 if delta > 0 else (-1.0 if delta < 0 else 0.0)
            dx = abs(delta)  # Eq. 3.4
            vmax = speed * self.v_limit(i, direction)
            amax = self.axes[i].wn * vmax / 6.0
            tr = vmax / amax  # Eq. 3.5
            total = (dx + tr * vmax) / vmax  # Eq. 3.6
            if dx == 0.0:
                th, trh = 0.0, 0.0
            elif tr > total / 2.0:  # triangular correction, Eq. 3.7-3.8
                th = 2.0 * math.sqrt(dx / amax)
                trh = th / 2.0
            else:
                th, trh = total, tr
            t_hat.append(th)
            t_ramp.append(trh)
            dxs.append(dx)
            dirs.append(direction)
        duration = max(t_hat)  # Eq. 3.9
        v_hat = tuple(
            0.0 if dxs[i] == 0.0 else dxs[i] / (duration - t_ramp[i])  # Eq. 3.10
            for i in range(self.n)
        )
        return Segment(
            start=tuple(float(s) for s in start),
            target=tuple(float(t) for t in target),
            direction=tuple(dirs),
            v_hat=v_hat,
            t_ramp=tuple(t_ramp),
            duration=duration,
        )

    def plan(
        self,
        start: Sequence[float],
        points: Sequence[Sequence[float]],
        speeds: Sequence[float] | None = None,
    ) -> list[Segment]:
        """Check every point against the limits, then plan all segments from ``start``."""
        if not points:
            raise PathError("a path needs at least one point")
        if len(points) > MAX_POINTS:
            raise PathError(f"a path has at most {MAX_POINTS} points, got {len(points)}")
        if speeds is not None and len(speeds) != len(points):
            raise PathError(f"{len(speeds)} speed factors given for {len(points)} points")
        for k, p in enumerate(points):
            self.check_point(k, p)
        for k, s in enumerate(speeds or ()):
            if not (isinstance(s, int | float) and MIN_SPEED <= s <= 1.0):
                raise PathError(f"point {k}: speed factor must be in [{MIN_SPEED:g}, 1], got {s!r}")
        if len(start) != self.n:
            raise PathError(f"start: expected {self.n} values, got {len(start)}")
        segments = []
        previous = tuple(float(s) for s in start)
        for k, p in enumerate(points):
            seg = self.plan_segment(previous, p, 1.0 if speeds is None else float(speeds[k]))
            segments.append(seg)
            previous = seg.target
        total = sum(seg.duration for seg in segments)
        if total > MAX_DURATION_S:
            raise PathError(f"the path would take {total:.0f} s, more than {MAX_DURATION_S:g} s")
        return segments

    # ---- commands (take effect at the next step) -----------------------------------------
    def reset(self) -> None:
        """Forget any path; hold the measured position from the next step on.

        The last references (``reference_positions()``) stay until that step replaces them.
        """
        self.state = PathState.IDLE
        self._segments: list[Segment] = []
        self._seg_index = 0
        self._t = 0.0
        self._elapsed_s = 0.0
        self._total_s = 0.0
        self._track_measured = True
        self._stop_v0 = [0.0] * self.n
        self._stop_x0 = [0.0] * self.n
        self._stop_decel = [0.0] * self.n
        self._stop_duration = 0.0

    def get_state(self) -> PathGeneratorState:
        return PathGeneratorState(
            mode=self.state,
            segments=tuple(self._segments),
            seg_index=self._seg_index,
            t=self._t,
            elapsed_s=self._elapsed_s,
            total_s=self._total_s,
            track_measured=self._track_measured,
            stop_v0=tuple(self._stop_v0),
            stop_x0=tuple(self._stop_x0),
            stop_decel=tuple(self._stop_decel),
            stop_duration=self._stop_duration,
            out=tuple(self._out),
        )

    def set_state(self, state: PathGeneratorState) -> None:
        n = self.n
        if (
            not all(len(v) == n for v in (state.stop_v0, state.stop_x0, state.stop_decel))
            or len(state.out) != 2 * n
            or any(len(seg.start) != n for seg in state.segments)
        ):
            raise ValueError(f"not the state of a path generator of {n} axes")
        self.state = state.mode
        self._segments = list(state.segments)
        self._seg_index = state.seg_index
        self._t = state.t
        self._elapsed_s = state.elapsed_s
        self._total_s = state.total_s
        self._track_measured = state.track_measured
        # copied into the existing lists: step() and stop() write them in place
        self._stop_v0[:] = state.stop_v0
        self._stop_x0[:] = state.stop_x0
        self._stop_decel[:] = state.stop_decel
        self._stop_duration = state.stop_duration
        self._out[:] = state.out

    def start(
        self,
        points: Sequence[Sequence[float]],
        start: Sequence[float] | None = None,
        speeds: Sequence[float] | None = None,
    ) -> list[Segment]:
        """Plan and start a path. ``start`` defaults to the current reference.

        Raises PathError (and changes nothing) when a point is outside the limits.
        """
        if self.state is not PathState.IDLE:
            raise PathError(f"cannot start a path while {self.state.value}")
        begin = self.reference_positions() if start is None else start
        segments = self.plan(begin, points, speeds)
        self._segments = segments
        self._seg_index = 0
        self._t = -self.ts  # the first step evaluates t = 0
        self._elapsed_s = -self.ts
        self._total_s = sum(s.duration for s in segments)
        self._track_measured = False
        self.state = PathState.RUNNING
        return segments

    def stop(self) -> None:
        """Controlled stop: ramp all velocities to zero together at <= their amax."""
        if self.state is not PathState.RUNNING:
            return
        n = self.n
        v0 = self._out[n:]
        x0 = self._out[:n]
        duration = 0.0
        for i in range(n):
            if v0[i] != 0.0:
                duration = max(duration, abs(v0[i]) / self.a_limit(i, v0[i]))
        self._stop_duration = duration
        for i in range(n):
            self._stop_v0[i] = v0[i]
            self._stop_x0[i] = x0[i]
            self._stop_decel[i] = v0[i] / duration if duration > 0.0 else 0.0
        self._t = 0.0
        self.state = PathState.STOPPING

    # ---- status ----
    def reference_positions(self) -> list[float]:
        return self._out[: self.n]

    @property
    def progress(self) -> float:
        """Fraction of the planned path time elapsed, 0..1 (1 when idle after a path)."""
        if self._total_s <= 0.0:
            return 0.0 if self._track_measured else 1.0
        return min(max(self._elapsed_s / self._total_s, 0.0), 1.0)

    @property
    def remaining_s(self) -> float:
        if self.state is PathState.RUNNING:
            return max(self._total_s - self._elapsed_s, 0.0)
        if self.state is PathState.STOPPING:
            return max(self._stop_duration - self._t, 0.0)
        return 0.0

    @property
    def tracking_measured(self) -> bool:
        """True until the first path since ``reset()``: the reference follows the sensors."""
        return self._track_measured

    @property
    def segment_index(self) -> int:
        return self._seg_index

    # ---- the tick ----
    def step(self, *positions: float) -> list[float]:
        """Advance one sample; returns [x_ref..., v_ref...] (the same list object each tick)."""
        out = self._out
        n = self.n
        if self.state is PathState.RUNNING:
            self._t += self.ts
            self._elapsed_s += self.ts
            seg = self._segments[self._seg_index]
            while self._t >= seg.duration:
                self._t -= seg.duration
                self._seg_index += 1
                if self._seg_index == len(self._segments):
                    for i in range(n):
                        out[i] = seg.target[i]
                        out[n + i] = 0.0
                    self.state = PathState.IDLE
                    self._elapsed_s = self._total_s
                    return out
                seg = self._segments[self._seg_index]
            self._evaluate(seg, self._t)
        elif self.state is PathState.STOPPING:
            self._t += self.ts
            t = min(self._t, self._stop_duration)
            for i in range(n):
                v0 = self._stop_v0[i]
                d = self._stop_decel[i]
                out[i] = self._stop_x0[i] + v0 * t - 0.5 * d * t * t
                out[n + i] = v0 - d * t
            if self._t >= self._stop_duration:
                for i in range(n):
                    out[n + i] = 0.0
                self.state = PathState.IDLE
        elif self._track_measured:
            for i in range(n):
                out[i] = positions[i]
                out[n + i] = 0.0
        else:
            for i in range(n):
                out[n + i] = 0.0
        return out

    def _evaluate(self, seg: Segment, t: float) -> None:
        """Eq. 3.11-3.13 in closed form at time t within the segment."""
        out = self._out
        n = self.n
        total = seg.duration
        for i in range(n):
            v = seg.v_hat[i]
            if v == 0.0:
                out[i] = seg.start[i]
                out[n + i] = 0.0
                continue
            tr = seg.t_ramp[i]
            if t < tr:
                vel = t * v / tr
                pos = 0.5 * v * t * t / tr
            elif t < total - tr:
                vel = v
                pos = v * (t - 0.5 * tr)
            else:
                tau = total - t
                vel = tau * v / tr
                pos = v * (total - tr) - 0.5 * v * tau * tau / tr
            d = seg.direction[i]
            out[i] = seg.start[i] + d * pos
            out[n + i] = d * vel
