"""The Zenoh HAL against a hostile peer on crane/<id>/emulator/sensors, on loopback only.

The test plays the emulator node itself (liveliness token, sensor publisher), so it decides
every message the HAL sees; each message is published and the HAL read until it has taken
it, one at a time (the HAL's subscription keeps only the newest sample).
"""

import json
import math
import threading
import time

import msgspec
import pytest
from conftest import free_port
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from config import load_crane
from config.bus import zenoh_config
from contracts.emulator import CHANNELS, ValvesMessage
from contracts.hal import Quality, plausible_ranges

zenoh = pytest.importorskip("zenoh")
RANGES = plausible_ranges(load_crane())
GOOD = {
    "slew_angle": 0.1,
    "main_stroke": 1.30,
    "knuckle_stroke": 1.90,
    "telescope_stroke": 2.0,
    **{ch: 50e5 for ch in CHANNELS if ch.startswith("p_")},
    "imu_alpha": 0.01,
    "imu_beta": -0.01,
    "wire_length": 2.0,
    **{ch: 0.0 for ch in CHANNELS if ch.startswith("spool_")},
}


def message(seq, **values):
    vals = {**GOOD, **values}
    return {
        "seq": seq,
        "tick": seq,
        "t": seq * 0.01,
        "values": vals,
        "valid": {ch: vals[ch] is not None for ch in CHANNELS},
    }


class FakeNode:
    """The emulator's side of the wire, driven by the test."""

    def __init__(self, crane_id):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.session = zenoh.open(zenoh_config(listen=[self.endpoint]))
        base = f"crane/{crane_id}/emulator"
        self.token = self.session.liveliness().declare_token(f"{base}/alive")
        self.pub = self.session.declare_publisher(
            f"{base}/sensors", congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.valves = self.session.declare_subscriber(
            f"{base}/valves", zenoh.handlers.FifoChannel(1000)
        )

    def close(self):
        self.session.close()


def open_hal(crane_id, **kwargs):
    """A ZenohHal on a FakeNode that publishes good samples until the HAL has one."""
    from io_drivers.zenoh_hal import ZenohHal

    node = FakeNode(crane_id)
    done = threading.Event()

    def feed():
        seq = 0
        while not done.is_set():
            seq += 1
            node.pub.put(json.dumps(message(seq)))
            time.sleep(0.01)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        hal = ZenohHal(crane_id, connect=(node.endpoint,), connect_timeout_s=30, **kwargs)
    finally:
        done.set()
        feeder.join()
    time.sleep(0.05)
    while hal._sub.try_recv() is not None:  # drain the feeder's last samples
        pass
    return node, hal


def _marker(hal):
    return hal.rejected, hal._last_seq, sum(h.rejected for h in hal.health().values())


def deliver(node, hal, payload, timeout=5.0):
    """Publish one payload and read until the HAL has taken it; the last Reading."""
    before = _marker(hal)
    node.pub.put(payload if isinstance(payload, bytes | str) else json.dumps(payload))
    deadline = time.monotonic() + timeout
    while True:
        r = hal.read()
        if _marker(hal) != before or time.monotonic() > deadline:
            return r
        time.sleep(0.001)


@pytest.fixture(scope="module")
def live():
    node, hal = open_hal("zs1", stale_periods=1000.0)  # staleness is not under test here
    yield node, hal
    hal.close()
    node.close()


def next_seq(hal):
    return hal._last_seq + 1


def test_a_message_without_values_is_rejected_not_raised(live):
    """It was stored as the latest sample and the next read() raised KeyError in the loop."""
    node, hal = live
    r = deliver(node, hal, message(next_seq(hal), main_stroke=1.40))
    assert r.values["main_stroke"] == 1.40 and r.quality["main_stroke"] is Quality.OK
    before = hal.health()["main_stroke"].reasons.get("malformed", 0)
    r = deliver(node, hal, {"seq": next_seq(hal)})
    assert hal.health()["main_stroke"].reasons["malformed"] == before + 1
    assert r.values["main_stroke"] == 1.40  # the last good value, unchanged
    r = hal.read()  # and the next read neither
    assert r.values["main_stroke"] == 1.40


def test_an_implausible_stroke_is_rejected_counted_and_never_used(live):
    """A spoofed main_stroke (5 m on a 1.06-1.81 m cylinder) was used and drove the valve."""
    node, hal = live
    deliver(node, hal, message(next_seq(hal), main_stroke=1.35, knuckle_stroke=1.90))
    h = hal.health()["main_stroke"]
    before = h.reasons.get("range", 0)
    for _ in range(24):
        r = deliver(node, hal, message(next_seq(hal), main_stroke=5.0, knuckle_stroke=1.91))
        assert r.values["main_stroke"] == 1.35
        assert r.values["knuckle_stroke"] == 1.91  # the other channels still update
    assert h.reasons["range"] == before + 24


@pytest.mark.parametrize(
    "values, reason",
    [
        ({"main_stroke": 1e999}, "malformed"),  # JSON Infinity
        ({"main_stroke": "1.3"}, "malformed"),
        ({"main_stroke": True}, "malformed"),
        ({"lidar": 1.0}, "malformed"),
        ({"p_main_a": -50e5}, "range"),
        ({"spool_main": 3.0}, "range"),
        ({"imu_alpha": 2.0}, "range"),
    ],
)
def test_bad_values_are_rejected_with_a_reason(live, values, reason):
    node, hal = live
    deliver(node, hal, message(next_seq(hal)))
    good = hal.read().values
    ch = next(iter(values)) if next(iter(values)) in CHANNELS else "main_stroke"
    before = hal.health()[ch].reasons.get(reason, 0)
    msg = message(next_seq(hal))
    msg["values"].update(values)
    r = deliver(node, hal, json.dumps(msg, allow_nan=True))
    assert hal.health()[ch].reasons[reason] == before + 1
    assert r.values[ch] == good[ch]


def test_sequence_numbers_going_back_or_jumping_are_rejected(live):
    node, hal = live
    deliver(node, hal, message(next_seq(hal), main_stroke=1.30))
    seq = hal._last_seq
    reasons = hal.health()["main_stroke"].reasons
    counts = {k: reasons.get(k, 0) for k in ("seq_backwards", "seq_repeat", "seq_jump")}
    deliver(node, hal, message(seq - 5, main_stroke=1.50))
    deliver(node, hal, message(seq, main_stroke=1.50))
    deliver(node, hal, message(seq + 10**9, main_stroke=1.50))  # would lock the real node out
    assert {k: reasons[k] - counts[k] for k in counts} == {
        "seq_backwards": 1,
        "seq_repeat": 1,
        "seq_jump": 1,
    }
    r = deliver(node, hal, message(seq + 1, main_stroke=1.31))
    assert r.values["main_stroke"] == 1.31  # the genuine stream goes on


def test_a_rejected_value_ages_to_missing():
    node, hal = open_hal("zs2", stale_periods=3.0)
    try:
        r = deliver(node, hal, message(next_seq(hal)))
        assert r.quality["main_stroke"] is Quality.OK
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:  # only implausible main strokes from now on
            r = deliver(node, hal, message(next_seq(hal), main_stroke=-1.0))
            if r.quality["main_stroke"] is Quality.MISSING:
                break
        assert r.quality["main_stroke"] is Quality.MISSING
        assert r.quality["knuckle_stroke"] is Quality.OK
    finally:
        hal.close()
        node.close()


_scalar = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6)
)
_json = st.recursive(
    _scalar,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=6,
)
_plausible = st.sampled_from(CHANNELS).flatmap(lambda ch: st.floats(*RANGES[ch]))
_channel_value = st.one_of(
    _plausible,
    _plausible,
    _plausible,
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([v for r in RANGES.values() for v in r]),
    st.floats(-1e3, 1e3),
    st.floats(-1e3, 1e3),
    st.none(),
    _json,
)


@st.composite
def sensor_messages(draw):
    """Mostly well-formed messages with hostile values, sequence numbers and fields; now and
    then any JSON or any bytes. (The common case is branch 0, where generation starts.)"""
    kind = draw(st.integers(0, 9))
    if kind == 9:
        return draw(st.binary(max_size=64))
    if kind == 8:
        return json.dumps(draw(_json), allow_nan=True)
    msg = message(0)
    how = draw(st.integers(0, 9))  # the seq: an offset from the HAL's last one, or anything
    if how <= 6:
        msg["seq"] = ("off", draw(st.sampled_from([1, 1, 2, 40])))
    elif how <= 8:
        msg["seq"] = ("off", draw(st.sampled_from([0, -3, 10**7])))
    else:
        msg["seq"] = ("raw", draw(_json))
    for ch in draw(st.lists(st.sampled_from(CHANNELS), max_size=4)):
        msg["values"][ch] = draw(_channel_value)
    for ch in draw(st.lists(st.sampled_from(CHANNELS), max_size=2)):
        msg["valid"][ch] = draw(st.booleans()) if draw(st.integers(0, 9)) else draw(_json)
    if draw(st.integers(0, 9)) == 9:  # a field missing, extra or of the wrong shape
        field = draw(st.sampled_from(["tick", "t", "values", "valid", "x"]))
        if draw(st.booleans()):
            msg.pop(field, None)
        else:
            msg[field] = draw(_json)
    return msg


@settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(msg=sensor_messages())
def test_random_messages_never_raise_nor_give_an_implausible_ok_value(live, msg):
    node, hal = live
    if isinstance(msg, dict):
        how, seq = msg["seq"]
        msg["seq"] = hal._last_seq + seq if how == "off" else seq
        msg = json.dumps(msg, allow_nan=True)
    r = deliver(node, hal, msg, timeout=2.0)
    # read() turns an exception of its own into a fault: none may have happened
    assert not any("receive error" in f for f in hal.faults), list(hal.faults)
    for ch in CHANNELS:
        if r.quality[ch] is Quality.OK:
            v = r.values[ch]
            lo, hi = RANGES[ch]
            assert math.isfinite(v) and lo <= v <= hi, (ch, v)


class RaisingPublisher:
    def put(self, payload):
        raise zenoh.ZError("session closed")


class RecordingPublisher:
    def __init__(self):
        self.sent = []

    def put(self, payload):
        self.sent.append(msgspec.json.decode(payload, type=ValvesMessage))


def test_safe_state_sends_neutral_at_once_and_latches(live):
    _, hal = live
    real = hal._pub
    rec = RecordingPublisher()
    hal._pub = rec
    try:
        hal.write({"main": 0.7, "slew": -0.3})
        hal.safe_state()
        assert rec.sent[-1].commands == [0.0] * 5  # neutral in the same call
        hal.write({"main": 0.7})
        assert rec.sent[-1].commands == [0.0] * 5  # and until reset
        hal.reset()
        hal.write({"main": 0.7})
        assert rec.sent[-1].commands[1] == 0.7
        assert [m.seq for m in rec.sent] == sorted({m.seq for m in rec.sent})
    finally:
        hal._pub = real
        hal.reset()


def test_safe_state_never_raises_when_the_transport_fails(live):
    _, hal = live
    real = hal._pub
    hal._pub = RaisingPublisher()
    try:
        hal.safe_state()  # no exception
        hal.write({"main": 0.5})
        assert hal.tx_errors >= 2
        assert any("Zenoh publish failed" in f for f in hal.faults)
        assert len(list(hal.faults)) == 1  # one entry, counted, however often it fails
    finally:
        hal._pub = real
        hal.reset()
