"""The block types a chain config may name, and how each is built from its YAML entry.

A builder gets the entry's parameters (a ``config.Section``), the actuator it is for (if any)
and the chain context (sample time, crane description). Parameters an actuator has in the crane
config (gains, deadbands, limits) default to those values and may be overridden per chain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from config import ConfigError, CraneConfig, Section
from control_blocks.adaptive import DifferentialAdaptiveFeedforward
from control_blocks.anti_swing import AntiSwingVelocity
from control_blocks.arithmetic import Saturation, WeightedSum
from control_blocks.deadband import ContinuousDeadbandCompensation, DeadbandCompensation
from control_blocks.feedback import PositionFeedback, PositionFeedforward
from control_blocks.filters import AdaptiveBandPass, HighPass, LowPass
from control_blocks.integrators import (
    BackwardDifference,
    BackwardEulerIntegrator,
    ConditionalIntegrator,
)
from control_blocks.path_generator import TrapezoidalPathGenerator


@dataclass(frozen=True)
class BuildContext:
    ts: float
    crane: CraneConfig


Builder = Callable[[Section, str | None, BuildContext], Any]


def _actuator(axis: str | None, ctx: BuildContext, params: Section):
    if axis is None:
        return None
    if axis not in ctx.crane.actuators:
        raise params.error("axis", f"unknown actuator {axis!r} for crane {ctx.crane.name!r}")
    return ctx.crane.actuators[axis]


def _path_generator(p: Section, axis: str | None, ctx: BuildContext) -> TrapezoidalPathGenerator:
    names = p.raw("axes")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise p.error("axes", f"expected a list of actuator names, got {names!r}")
    for n in names:
        if n not in ctx.crane.actuators:
            raise p.error("axes", f"unknown actuator {n!r} for crane {ctx.crane.name!r}")
    return TrapezoidalPathGenerator(
        ctx.ts,
        ctx.crane.axes(names),
        u_threshold=p.number("u_threshold", ctx.crane.u_threshold),
    )


def _integrator_params(p: Section) -> dict:
    """initial, limits and leak of the integrator blocks (both types take the same ones)."""
    return {
        "initial": p.number("initial", 0.0),
        "lower": p.number("lower") if p.has("lower") else float("-inf"),
        "upper": p.number("upper") if p.has("upper") else float("inf"),
        "leak_tc": p.number("leak_tc") if p.has("leak_tc") else None,
    }


def _position_feedforward(p: Section, axis: str | None, ctx: BuildContext) -> PositionFeedforward:
    a = _actuator(axis, ctx, p)
    return PositionFeedforward(
        kp=p.number("kp", a.kp if a else ...),
        kff_out=p.number("kff_out", a.kff_out if a else ...),
        kff_in=p.number("kff_in", a.kff_in if a else ...),
        u_max=p.number("u_max", 1.0),
    )


def _position_feedback(p: Section, axis: str | None, ctx: BuildContext) -> PositionFeedback:
    a = _actuator(axis, ctx, p)
    return PositionFeedback(kp=p.number("kp", a.kp if a else ...))


def _adaptive(p: Section, axis: str | None, ctx: BuildContext) -> DifferentialAdaptiveFeedforward:
    block = DifferentialAdaptiveFeedforward(
        ctx.ts,
        rule=p.string("rule", "mit", choices=("mit", "sign_sign")),
        gamma=p.number("gamma", 200.0),
        z_out=p.number("z_out", 0.0),
        z_in=p.number("z_in", 0.0),
        z_min=p.number("z_min", 0.0),
        z_max=p.number("z_max", 200.0),
        k_tanh=p.number("k_tanh", 100.0),
        freeze=p.boolean("freeze", False),
    )
    block.state_file = p.string("state_file", None) if p.has("state_file") else None
    if block.state_file and Path(block.state_file).exists():
        try:
            block.load(block.state_file)
        except ValueError as exc:
            raise p.error("state_file", str(exc)) from None
    return block


def _anti_swing(p: Section, axis: str | None, ctx: BuildContext) -> AntiSwingVelocity:
    return AntiSwingVelocity(
        ctx.crane.geometry,
        ka=p.number("ka", None) if p.has("ka") else None,
        zeta=p.number("zeta", None) if p.has("zeta") else None,
        planar=p.boolean("planar", False),
        x_t=p.number("x_t", 0.0),
        max_rate=p.number("max_rate", 0.02),
        max_slew_rate=p.number("max_slew_rate", 0.05),
        det_full=p.number("det_full", 3.0),
    )


def _deadband(cls):
    def build(p: Section, axis: str | None, ctx: BuildContext):
        a = _actuator(axis, ctx, p)
        return cls(
            u_out=p.number("u_out", a.deadband_out if a else ...),
            u_in=p.number("u_in", a.deadband_in if a else ...),
            transition=p.number("transition", 0.01),
        )

    return build


def _high_pass(p: Section, axis: str | None, ctx: BuildContext) -> HighPass:
    tf = p.number("tf", None) if p.has("tf") else None
    wf = p.number("wf", None) if p.has("wf") else None
    return HighPass(ctx.ts, tf=tf, wf=wf)


BLOCK_TYPES: dict[str, Builder] = {
    "path_generator": _path_generator,
    "position_feedforward": _position_feedforward,
    "position_feedback": _position_feedback,
    "adaptive_feedforward": _adaptive,
    "anti_swing": _anti_swing,
    "deadband": _deadband(DeadbandCompensation),
    "deadband_continuous": _deadband(ContinuousDeadbandCompensation),
    "high_pass": _high_pass,
    "low_pass": lambda p, axis, ctx: LowPass(ctx.ts, p.number("wf")),
    "band_pass_adaptive": lambda p, axis, ctx: AdaptiveBandPass(
        ctx.ts, p.number("wf_min", 0.1), p.number("wf_max", 1000.0)
    ),
    "integrator": lambda p, axis, ctx: BackwardEulerIntegrator(ctx.ts, **_integrator_params(p)),
    "conditional_integrator": lambda p, axis, ctx: ConditionalIntegrator(
        ctx.ts, p.number("u_limit", 0.99), **_integrator_params(p)
    ),
    "differentiator": lambda p, axis, ctx: BackwardDifference(
        ctx.ts, p.number("wf", None) if p.has("wf") else None
    ),
    "sum": lambda p, axis, ctx: WeightedSum(p.numbers("weights")),
    "saturation": lambda p, axis, ctx: Saturation(p.number("lower", -1.0), p.number("upper", 1.0)),
}


def build_block(
    type_name: str, params: Section, axis: str | None, ctx: BuildContext, where: Section
) -> Any:
    """Build one block; constructor errors become ConfigErrors naming the file and key."""
    if type_name not in BLOCK_TYPES:
        raise where.error(
            "type", f"unknown block type {type_name!r} (known: {', '.join(BLOCK_TYPES)})"
        )
    try:
        return BLOCK_TYPES[type_name](params, axis, ctx)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(where.file, f"{where.key}.params", str(exc)) from None
