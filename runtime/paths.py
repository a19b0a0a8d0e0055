"""Path files: YAML in SI units (m, rad), one mapping of actuator positions per point.

    name: demo
    points:
      - {slew: 0.0, main: 1.30, knuckle: 1.90}
      - {slew: 0.5, main: 1.45, knuckle: 1.75, speed: 0.5}

A point may leave an actuator out (it then stays where the previous point left it) and may
carry ``speed`` in (0, 1] to scale that segment's velocity limits. Errors name the file, the
point, the actuator and the limit; malformed YAML is refused with its line number.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from config import ConfigError, CraneConfig, Section, load_yaml, parse_yaml


@dataclass(frozen=True)
class PathSpec:
    name: str
    axes: tuple[str, ...]
    points: list[list[float | None]]  # None: keep the previous point's value
    speeds: list[float]

    def resolve(self, start: list[float]) -> list[list[float]]:
        """Fill left-out values from the previous point (the first from ``start``)."""
        out, prev = [], list(start)
        for p in self.points:
            prev = [prev[i] if v is None else v for i, v in enumerate(p)]
            out.append(prev)
        return out


def load_path(
    path: str | Path, crane: CraneConfig, axes: tuple[str, ...], text: str | None = None
) -> PathSpec:
    """Load and check a path file (or ``text``, a path file's content, named ``path``)."""
    data = load_yaml(path) if text is None else parse_yaml(text, path)
    root = Section(data, path)
    root.reject_unknown(("name", "description", "points"))
    raw_points = root.raw("points")
    if not isinstance(raw_points, list) or not raw_points:
        raise root.error("points", "expected a non-empty list of points")
    points, speeds = [], []
    for k, raw in enumerate(raw_points):
        p = Section(raw, path, f"points[{k}]")
        for key in p.names():
            if key != "speed" and key not in axes:
                raise p.error(
                    key, f"actuator {key!r} is not driven by this controller ({', '.join(axes)})"
                )
        row: list[float | None] = []
        for name in axes:
            if not p.has(name):
                row.append(None)
                continue
            v = p.number(name)
            spec = crane.actuators[name]
            if v < spec.lower:
                raise p.error(
                    name, f"{v:g} {spec.unit} is below the {name} limit {spec.lower:g} {spec.unit}"
                )
            if v > spec.upper:
                raise p.error(
                    name, f"{v:g} {spec.unit} is above the {name} limit {spec.upper:g} {spec.unit}"
                )
            row.append(v)
        points.append(row)
        speeds.append(p.number("speed", 1.0, lo=0.0, hi=1.0, lo_open=True))
    if all(v is None for v in points[0]):
        raise ConfigError(path, "points[0]", "names no actuator")
    return PathSpec(root.string("name", Path(path).stem), tuple(axes), points, speeds)
