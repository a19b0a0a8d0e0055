"""Messages on crane/<id>/emulator/*: the plant emulator node and the runtime's Zenoh HAL.

Every message is a strict, bounded msgspec Struct: unknown fields refused, every float finite
and within a generous bound, every sequence and mapping of bounded length, every string of
bounded length. Decoding one of these is the only way either side reads the wire, so a
malformed message fails in one place with an error that names the field. The *physical*
plausibility of a sensor value (is this stroke possible on this crane?) is not a wire
question; the HAL checks it (contracts/hal.py ``plausible_ranges``).

This module imports nothing of ours outside contracts: both sides depend on it, not on each
other.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

import msgspec
from msgspec import Meta, Struct

# ---- names: the emulator's sensor channels and valve sections ----
from contracts.signals import ACTUATORS  # VALVES: the order of every command list

STROKES = ("main_stroke", "knuckle_stroke", "telescope_stroke")
PRESSURES = tuple(f"p_{a}_{s}" for a in ACTUATORS for s in "ab")
SPOOLS = tuple(f"spool_{a}" for a in ACTUATORS)
CHANNELS = ("slew_angle", *STROKES, *PRESSURES, "imu_alpha", "imu_beta", "wire_length", *SPOOLS)

# ---- bounded scalar types ----
# No SI quantity of this crane comes near 1e12 (pressures are ~1e7 Pa); the bound only refuses
# absurd numbers, and with it NaN and infinity (JSON has neither; 1e999 decodes as out of range).
Finite = Annotated[float, Meta(ge=-1e12, le=1e12)]
Seq = Annotated[int, Meta(ge=0, le=2**53)]
Tick = Annotated[int, Meta(ge=0, le=2**53)]
Time = Annotated[float, Meta(ge=0.0, le=1e10)]
Command = Annotated[float, Meta(ge=-1.0, le=1.0)]
Commands = Annotated[list[Command], Meta(min_length=4, max_length=5)]
Name = Annotated[str, Meta(min_length=1, max_length=64)]
Vec3 = tuple[Finite, Finite, Finite]
Text = Annotated[str, Meta(max_length=2000)]

_STRICT: dict[str, Any] = {"forbid_unknown_fields": True}

# One field per channel, in CHANNELS order (``msgspec.structs.astuple`` gives them in that
# order): a missing or unknown channel is refused, and decoding into a struct is cheaper than
# into a dict at 100 Hz.
SensorValues = msgspec.defstruct(
    "SensorValues", [(ch, Finite | None) for ch in CHANNELS], **_STRICT
)
SensorValid = msgspec.defstruct("SensorValid", [(ch, bool) for ch in CHANNELS], **_STRICT)


# ---- EHA servo drives (Paper D): a drive's speed set-point is its cylinder's valve slot (a
# share of its maximum speed, as on every HAL); these carry its control word and its report
Word = Annotated[int, Meta(ge=0, le=0xFFFF)]
FaultCode = Annotated[int, Meta(ge=0, le=255)]
Rpm = Annotated[float, Meta(ge=-1e5, le=1e5)]
Nm = Annotated[float, Meta(ge=-1e5, le=1e5)]
Volt = Annotated[float, Meta(ge=-1e4, le=1e5)]


class DriveCommand(Struct, forbid_unknown_fields=True):
    """One drive's control word: enable operation, open the load-holding poppets, and a fault
    reset (applied once per message that carries it)."""

    enable: bool
    load_holding: bool
    fault_reset: bool = False


class DriveStatus(Struct, forbid_unknown_fields=True):
    """What one drive reports: CiA 402 status word, speed, torque, DC-link voltage, fault code
    (0 none), whether its load-holding poppets are open."""

    status_word: Word
    speed_rpm: Rpm
    torque: Nm
    dc_link_v: Volt
    fault: FaultCode
    lh_open: bool


DriveCommands = Annotated[dict[Name, DriveCommand], Meta(max_length=4)]
DriveReports = Annotated[dict[Name, DriveStatus], Meta(max_length=4)]


class SensorMessage(Struct, forbid_unknown_fields=True, omit_defaults=True):
    """crane/<id>/emulator/sensors, every tick. ``values[ch]`` is None where there is none;
    ``drives``: each EHA drive's report (absent on a plant without drives)."""

    seq: Seq
    tick: Tick
    t: Time
    values: SensorValues  # type: ignore[valid-type]
    valid: SensorValid  # type: ignore[valid-type]
    drives: DriveReports | None = None


class TruthMessage(Struct, forbid_unknown_fields=True):
    """crane/<id>/emulator/truth, every tick: what really happened (tests, benchmarks)."""

    seq: Seq
    tick: Tick
    t: Time
    actuators: Annotated[dict[Name, Finite], Meta(max_length=8)]
    tip: Vec3
    tip_rigid: Vec3
    payload: Vec3
    alpha: Finite
    beta: Finite
    flex_angle: Finite
    supply_pressure: Finite
    hydraulic_power: Finite
    energy_drawn: Finite


class ValvesMessage(Struct, forbid_unknown_fields=True, omit_defaults=True):
    """crane/<id>/emulator/valves: slew, main, knuckle, telescope[, winch], each -1..1;
    ``drives``: the EHA drives' control words (absent: a valve-only controller)."""

    seq: Seq
    commands: Commands
    drives: DriveCommands | None = None


# ---- queries (payload JSON object; an empty payload is {}) ----
class StepRequest(Struct, forbid_unknown_fields=True, omit_defaults=True):
    commands: Commands | None = None
    drives: DriveCommands | None = None


class StepReply(Struct, forbid_unknown_fields=True):
    sensors: SensorMessage
    truth: TruthMessage


# A reset's numbers are bounded to what the emulator can start from; the emulator checks the
# pose against its strokes itself (and says which actuator is outside).
Angle = Annotated[float, Meta(ge=-1.5, le=1.5)]  # rad: the payload hangs below the tip


class ResetRequest(Struct, forbid_unknown_fields=True):
    pose: Annotated[dict[Name, Finite], Meta(max_length=8)] | None = None
    payload_mass: Annotated[float, Meta(ge=0.0, le=1e4)] | None = None  # kg
    wire_length: Annotated[float, Meta(gt=0.0, le=60.0)] | None = None  # m
    alpha: Angle = 0.0
    beta: Angle = 0.0
    seed: Annotated[int, Meta(ge=0, le=2**63 - 1)] | None = None


class ResetReply(Struct, forbid_unknown_fields=True):
    tick: Tick


class EmptyRequest(Struct, forbid_unknown_fields=True):
    """info and shutdown take no arguments."""


class InfoReply(Struct, forbid_unknown_fields=True):
    mode: Name
    tick: Tick
    crane_id: Name
    command_timeout_s: Finite
    command_timeouts: Seq
    bad_commands: Seq
    step_s: Finite
    tick_s: Finite


class ShutdownReply(Struct, forbid_unknown_fields=True):
    stopping: bool


class ErrorReply(Struct, forbid_unknown_fields=True):
    """Every refused request gets one, saying why."""

    error: Text


# ---- fault injection: one struct per kind, told apart by the "kind" field ----
class _Fault(Struct, forbid_unknown_fields=True, tag_field="kind"):
    pass


class SensorFreeze(_Fault, tag="sensor_freeze"):
    channel: Name


class SensorDropout(_Fault, tag="sensor_dropout"):
    channel: Name


class SensorClear(_Fault, tag="sensor_clear"):
    channel: Name | None = None


class ValveStuck(_Fault, tag="valve_stuck"):
    actuator: Name


class ValveFree(_Fault, tag="valve_free"):
    actuator: Name


class ValveSlow(_Fault, tag="valve_slow"):
    actuator: Name
    factor: Annotated[float, Meta(ge=1.0, le=1e3)] = 5.0


class DriveFault(_Fault, tag="drive_fault"):
    """An EHA drive's own fault (an encoder, a phase), as the drive reports one."""

    actuator: Name


class SupplyLoss(_Fault, tag="supply_loss"):
    pass


class SupplyRestore(_Fault, tag="supply_restore"):
    pass


# Bounds far beyond any test's disturbance, so a typo cannot throw the payload off the crane.
Impulse = Annotated[float, Meta(ge=-1e4, le=1e4)]  # N s
Force = Annotated[float, Meta(ge=-1e5, le=1e5)]  # N


class PayloadImpulse(_Fault, tag="payload_impulse"):
    impulse: tuple[Impulse, Impulse, Impulse]


class WindGust(_Fault, tag="wind_gust"):
    force: tuple[Force, Force, Force]
    duration_s: Annotated[float, Meta(gt=0.0, le=3600.0)]


FaultRequest = (
    SensorFreeze
    | SensorDropout
    | SensorClear
    | ValveStuck
    | ValveFree
    | ValveSlow
    | DriveFault
    | SupplyLoss
    | SupplyRestore
    | PayloadImpulse
    | WindGust
)
FAULT_KINDS = tuple(t.__struct_config__.tag for t in FaultRequest.__args__)


class FaultReply(Struct, forbid_unknown_fields=True):
    applied: Name


# ---- decoding with errors a person can act on ----
class WireError(ValueError):
    """A message does not match its schema; the text says which field and why."""


class _Kind(Struct):
    kind: Any = None


_fault_decoder = msgspec.json.Decoder(FaultRequest)
_kind_decoder = msgspec.json.Decoder(_Kind)
_MISSING = re.compile(r"Object missing required field `(\w+)`")


def decode_request(raw: bytes, schema: type[Struct]) -> Any:
    """A query's arguments (an empty payload is {}); WireError naming what was wrong."""
    try:
        return msgspec.json.decode(raw or b"{}", type=schema)
    except msgspec.ValidationError as exc:
        text = str(exc)
        if text.startswith("Expected `object`"):
            raise WireError("the request payload must be a JSON object") from None
        if schema is StepRequest and "$.commands" in text:
            raise WireError(
                f"'commands' must be a list of 4 or 5 numbers in -1..1 ({text})"
            ) from None
        raise WireError(f"bad arguments: {text}") from None
    except msgspec.DecodeError as exc:
        raise WireError(f"malformed JSON: {exc}") from None


def decode_fault(raw: bytes) -> FaultRequest:
    """A fault-injection query; WireError naming the unknown kind or the missing argument."""
    try:
        return _fault_decoder.decode(raw or b"{}")
    except msgspec.ValidationError as exc:
        text = str(exc)
    except msgspec.DecodeError as exc:
        raise WireError(f"malformed JSON: {exc}") from None
    if text.startswith("Expected `object`"):
        raise WireError("the request payload must be a JSON object")
    try:
        kind = _kind_decoder.decode(raw or b"{}").kind
    except msgspec.DecodeError as exc:  # the schema stopped at a field before the bad JSON
        raise WireError(f"malformed JSON: {exc}") from None
    if not isinstance(kind, str) or kind not in FAULT_KINDS:
        shown = kind if isinstance(kind, str | None) else type(kind).__name__
        raise WireError(f"unknown fault kind {shown!r} (kinds: {', '.join(FAULT_KINDS)})")
    missing = _MISSING.match(text)
    if missing:
        raise WireError(f"fault {kind!r} needs the argument {missing.group(1)!r}")
    raise WireError(f"fault {kind!r} refused: {text}")


MAX_ERROR_REPLY_BYTES = 4096


def error_text(raw: bytes, limit: int = 200) -> str:
    """The ``error`` of an error reply, bounded and printable (it reaches the operator's
    status line: no terminal control sequences); a reply that is not one is said so."""
    if len(raw) > MAX_ERROR_REPLY_BYTES:  # not read: a real one is a line of text
        return f"error reply too large ({len(raw)} bytes)"
    try:
        text = msgspec.json.decode(raw, type=ErrorReply).error[:limit]
    except msgspec.DecodeError:
        return f"unreadable error reply ({len(raw)} bytes)"
    return "".join(c if c.isprintable() else "?" for c in text)


def encode(msg: Struct) -> bytes:
    return msgspec.json.encode(msg)
