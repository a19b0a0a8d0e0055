"""How long the path generator takes to plan a path of the largest size a path file may have.

Planning runs inside the tick that starts the path, so its time at the point cap
(``MAX_POINTS``) is what that tick costs on top of the chain. Prints the median and p99 of
``start()`` with MAX_POINTS random points on the 3-actuator path chain's limits.
"""

from __future__ import annotations

import platform

from control_blocks.path_generator import MAX_POINTS, TrapezoidalPathGenerator


def _measure_planning(repeats: int = 200) -> tuple[float, float]:
    """Median and p99 ms of the generator's start() with MAX_POINTS random points."""
    import random
    import statistics
    import time

    from config import load_crane

    crane = load_crane()
    limits = crane.axes(["slew", "main", "knuckle"])
    gen = TrapezoidalPathGenerator(0.01, limits, crane.u_threshold)
    rng = random.Random(1)
    pts = [[rng.uniform(a.lower, a.upper) for a in limits] for _ in range(MAX_POINTS)]
    speeds = [1.0] * MAX_POINTS
    times = []
    for _ in range(repeats):
        gen.reset()
        t = time.perf_counter()
        try:
            gen.start(pts, start=[0.0, 1.3, 1.9], speeds=speeds)
        finally:
            times.append(time.perf_counter() - t)
    times.sort()
    return statistics.median(times) * 1e3, times[int(0.99 * (len(times) - 1))] * 1e3


if __name__ == "__main__":
    print(f"machine: {platform.machine()}, Python {platform.python_version()}")
    median_ms, p99_ms = _measure_planning(1000)
    print(f"start() with {MAX_POINTS} points: median {median_ms:.3f} ms, p99 {p99_ms:.3f} ms")
