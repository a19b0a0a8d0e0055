"""Build the HAL a run config asks for: sim, zenoh or can. One place decides the backend."""

from __future__ import annotations

from config import Section


def make_hal(sec: Section, crane_id: str = "hmf1", period_s: float = 0.01):
    """``sec`` is the run config's ``hal:`` section; errors name the file and key."""
    backend = sec.string("backend", choices=("sim", "zenoh", "can"))
    if backend == "sim":
        from io_drivers.sim import SimHal
        from plant_emulator.model import CraneEmulator
        from plant_emulator.params import DEFAULT_EMULATOR, load_emulator

        s = sec.section("sim") if sec.has("sim") else Section({}, sec.file, f"{sec.key}.sim")
        s.reject_unknown(("emulator", "payload_mass", "wire_length", "pose", "seed"))
        emu = CraneEmulator(load_emulator(s.string("emulator", str(DEFAULT_EMULATOR))))
        pose = s.raw("pose", None)
        try:
            emu.reset(
                pose=pose,
                payload_mass=s.number("payload_mass", None) if s.has("payload_mass") else None,
                wire_length=s.number("wire_length", None) if s.has("wire_length") else None,
                seed=s.integer("seed", None) if s.has("seed") else None,
            )
        except ValueError as exc:
            raise s.error("pose", str(exc)) from None
        return SimHal(emu)
    if backend == "zenoh":
        from io_drivers.zenoh_hal import ZenohHal

        z = sec.section("zenoh")
        z.reject_unknown(("connect", "listen", "lockstep", "stale_periods", "connect_timeout_s"))
        return ZenohHal(
            crane_id=crane_id,
            connect=tuple(z.raw("connect", [])),
            listen=tuple(z.raw("listen", [])),
            lockstep=z.boolean("lockstep", False),
            period_s=period_s,
            stale_periods=z.number("stale_periods", 3.0, lo=1.0),
            connect_timeout_s=z.number("connect_timeout_s", 30.0, lo=0.1),
        )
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
    options = c.raw("options", {}) or {}
    if not isinstance(options, dict):
        raise c.error("options", "expected a mapping of python-can bus options")
    bus = open_bus(c.string("interface"), c.string("channel"), **options)
    mm = MessageMap(c.string("dbc")) if c.has("dbc") else MessageMap()
    return CanHal(
        bus,
        mm,
        stale_periods=c.number("stale_periods", 3.0, lo=1.0),
        max_error_frames=c.integer("max_error_frames", 1, lo=1),
        tx_fail_ticks=c.integer("tx_fail_ticks", 3, lo=1),
        log=c.string("log", None) if c.has("log") else None,
    )
