"""Build the HAL a run config asks for: sim, zenoh or can. One place decides the backend.

Every mistake in the ``hal:`` section is a ConfigError naming the file and the key, raised
before anything is opened: a string where a list belongs (which would become a tuple of
characters), a DBC file that is not there, bus options of the wrong type, a pose that is not
a mapping of actuator positions.
"""

from __future__ import annotations

from pathlib import Path

from config import ConfigError, Section
from config.bus import endpoints, for_opener

# python-can bus options are keyword arguments of plain scalar types (bitrate, port, fd, ...)
_OPTION_TYPES = (str, int, float, bool)


def make_hal(
    sec: Section,
    crane_id: str = "hmf1",
    period_s: float = 0.01,
    zenoh_extra: dict | None = None,
    crane=None,
):
    """``sec`` is the run config's ``hal:`` section; errors name the file and key.

    ``crane`` (a ``CraneConfig``) sets the physical ranges a sensor value must lie in
    (``io_drivers.base.plausible_ranges``); without it the default crane file's.

    ``zenoh_extra`` is the run config's Zenoh authentication and access control
    (``RunConfig.zenoh_extra``); the zenoh backend's session uses it, as a session that opens
    its link to the emulator node (``config.bus.for_opener``).
    """
    backend = sec.string("backend", choices=("sim", "zenoh", "can"))
    if backend == "sim":
        return _sim(sec)
    if backend == "zenoh":
        from io_drivers.base import plausible_ranges
        from io_drivers.zenoh_hal import ZenohHal

        z = sec.section("zenoh")
        z.reject_unknown(("connect", "listen", "lockstep", "stale_periods", "connect_timeout_s"))
        connect, listen = endpoints(z, "connect"), endpoints(z, "listen")
        if not connect and not listen:
            raise z.error("connect", "expected the emulator node's endpoint (or a listen one)")
        return ZenohHal(
            crane_id=crane_id,
            connect=connect,
            listen=listen,
            lockstep=z.boolean("lockstep", False),
            period_s=period_s,
            stale_periods=z.number("stale_periods", 3.0, lo=1.0),
            connect_timeout_s=z.number("connect_timeout_s", 30.0, lo=0.1),
            zenoh_extra=for_opener(zenoh_extra) if zenoh_extra else None,
            ranges=plausible_ranges(crane) if crane is not None else None,
        )
    return _can(sec)


def _sim(sec: Section):
    from contracts.signals import check_pose
    from io_drivers.sim import SimHal
    from plant_emulator.model import CraneEmulator
    from plant_emulator.params import DEFAULT_EMULATOR, load_emulator

    s = sec.section("sim") if sec.has("sim") else Section({}, sec.file, f"{sec.key}.sim")
    s.reject_unknown(("emulator", "payload_mass", "wire_length", "pose", "seed"))
    pose = s.raw("pose", None)
    if pose is not None:
        try:  # the shape first: building the emulator takes a while
            check_pose(pose)
        except ValueError as exc:
            raise s.error("pose", str(exc)) from None
    payload_mass = s.number("payload_mass", None, lo=0.0) if s.has("payload_mass") else None
    wire_length = s.number("wire_length", None, lo=0.0) if s.has("wire_length") else None
    seed = s.integer("seed", None) if s.has("seed") else None
    emu = CraneEmulator(load_emulator(s.string("emulator", str(DEFAULT_EMULATOR))))
    try:
        emu.reset(pose=pose, payload_mass=payload_mass, wire_length=wire_length, seed=seed)
    except ValueError as exc:
        raise s.error("pose", str(exc)) from None
    return SimHal(emu)


def _can(sec: Section):
    from io_drivers.can_frames import MessageMap
    from io_drivers.can_hal import CanHal, open_bus

    c = sec.section("can")
    c.reject_unknown(
        (
            "interface",
            "channel",
            "dbc",
            "options",
            "stale_periods",
            "max_error_frames",
            "tx_fail_ticks",
            "log",
        )
    )
    interface, channel = c.string("interface"), c.string("channel")
    options = c.raw("options", {})
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise c.error("options", f"expected a mapping of python-can bus options, got {options!r}")
    for name, value in options.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise c.error("options", f"option name {name!r} is not a python-can keyword")
        if not isinstance(value, _OPTION_TYPES):
            raise c.error(
                f"options.{name}", f"expected a string, number or true/false, got {value!r}"
            )
    mm = _message_map(c, MessageMap) if c.has("dbc") else MessageMap()
    stale = c.number("stale_periods", 3.0, lo=1.0)
    max_err = c.integer("max_error_frames", 1, lo=1)
    tx_fail = c.integer("tx_fail_ticks", 3, lo=1)
    log = c.string("log", None) if c.has("log") else None
    try:
        bus = open_bus(interface, channel, **options)
    except TypeError as exc:  # an option this interface does not take
        raise c.error("options", f"not accepted by interface {interface!r}: {exc}") from None
    return CanHal(
        bus, mm, stale_periods=stale, max_error_frames=max_err, tx_fail_ticks=tx_fail, log=log
    )


def _message_map(c: Section, message_map):
    """The DBC named by ``dbc``, relative to the run config's folder like its other files."""
    dbc = Path(c.string("dbc"))
    if not dbc.is_absolute():
        dbc = Path(c.file).parent / dbc
    if not dbc.is_file():
        raise c.error("dbc", f"DBC file {dbc} not found")
    try:
        return message_map(dbc)
    except ConfigError:
        raise
    except Exception as exc:  # cantools raises its own parse errors, not one base class
        raise c.error("dbc", f"cannot load DBC file {dbc}: {exc}") from None
