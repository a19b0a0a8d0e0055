"""The emulator wire schemas (contracts/emulator.py) on their own, without a network.

Any bytes into any decoder give a message or a refusal (msgspec.DecodeError, WireError), never
another exception; what the emulator really sends passes both the schema and the HAL's
plausibility ranges, even at the end stops with the heaviest load (a false refusal would read
as a stale sensor and stop the crane).
"""

import contextlib
import json

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config import load_crane
from contracts.emulator import (
    CHANNELS,
    FAULT_KINDS,
    ResetRequest,
    SensorMessage,
    StepReply,
    StepRequest,
    TruthMessage,
    ValvesMessage,
    WireError,
    decode_fault,
    decode_request,
    encode,
)
from contracts.hal import plausible_ranges
from plant_emulator.model import CraneEmulator
from plant_emulator.node import sensor_message, truth_message

RANGES = plausible_ranges(load_crane())
SCHEMAS = (SensorMessage, TruthMessage, ValvesMessage, StepReply)

_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.sampled_from([*CHANNELS, "seq", "kind", "commands", "x"]), inner)
    ),
    max_leaves=10,
)
_payload = st.binary(max_size=64) | _json.map(lambda v: json.dumps(v, allow_nan=True).encode())


@settings(max_examples=300, deadline=None, derandomize=True)
@given(raw=_payload)
def test_any_payload_is_decoded_or_refused_never_anything_else(raw):
    for schema in SCHEMAS:
        with contextlib.suppress(msgspec.DecodeError):
            msgspec.json.decode(raw, type=schema)
    for schema in (StepRequest, ResetRequest):
        with contextlib.suppress(WireError):
            decode_request(raw, schema)
    try:
        decode_fault(raw)
    except WireError as exc:
        assert str(exc)  # says why


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    kind=st.sampled_from(FAULT_KINDS),
    args=st.dictionaries(
        st.sampled_from(["channel", "actuator", "factor", "impulse", "force", "duration_s"]),
        _json,
        max_size=3,
    ),
)
def test_a_refused_fault_names_its_kind(kind, args):
    try:
        decode_fault(json.dumps({"kind": kind, **args}, allow_nan=True).encode())
    except WireError as exc:
        assert repr(kind) in str(exc) or "malformed JSON" in str(exc)


def run_to_the_stops(emu, ticks):
    """Every actuator full out, then full in: the strokes sit on their end stops."""
    for u in (1.0, -1.0):
        for _ in range(ticks):
            yield emu.step([u, u, u, u, 0.0])


@pytest.mark.parametrize("payload_mass", [0.0, 581.0])
def test_what_the_emulator_sends_passes_the_schema_and_the_ranges(payload_mass):
    emu = CraneEmulator()
    emu.reset(payload_mass=payload_mass, alpha=0.3)
    decoder = msgspec.json.Decoder(StepReply)
    seen = {ch: [float("inf"), -float("inf")] for ch in CHANNELS}
    for seq, (sample, truth) in enumerate(run_to_the_stops(emu, 3500), start=1):
        s = sensor_message(seq, sample)
        reply = decoder.decode(encode(StepReply(sensors=s, truth=truth_message(seq, 0, truth))))
        for ch, v in zip(CHANNELS, msgspec.structs.astuple(reply.sensors.values), strict=True):
            lo, hi = RANGES[ch]
            assert v is not None and lo <= v <= hi, (ch, v, seq)
            seen[ch] = [min(seen[ch][0], v), max(seen[ch][1], v)]
    for ch in ("main_stroke", "knuckle_stroke", "telescope_stroke", "slew_angle"):
        lo, hi = RANGES[ch]
        span = hi - lo
        assert seen[ch][0] < lo + 0.1 * span and seen[ch][1] > hi - 0.1 * span, (ch, seen[ch])


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    seq=st.integers(0, 2**53),
    commands=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=5),
)
def test_valve_commands_round_trip_exactly(seq, commands):
    msg = msgspec.json.decode(encode(ValvesMessage(seq=seq, commands=commands)), type=ValvesMessage)
    assert msg.seq == seq and msg.commands == commands
