"""The run config (config/run/*.yaml): which chain, crane id, clock and HAL backend.

Every key is checked on load; an error names the file and the key.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from config import Section, load_yaml
from config.bus import DEFAULT_RUNTIME_ENDPOINT, zenoh_auth
from runtime.chain import ControllerConfig, load_controller
from runtime.rt import RtSettings
from runtime.scheduler import OverrunPolicy


@dataclasses.dataclass
class RunConfig:
    file: str
    controller: ControllerConfig
    crane_id: str
    clock: str
    hal: Section
    zenoh_listen: list[str] = dataclasses.field(default_factory=lambda: [DEFAULT_RUNTIME_ENDPOINT])
    zenoh_extra: dict = dataclasses.field(default_factory=dict)


def load_run_config(path: str | Path) -> RunConfig:
    path = Path(path)
    root = Section(load_yaml(path), path)
    root.reject_unknown(
        ("controller", "crane_id", "clock", "hal", "rt", "scheduler", "zenoh", "description")
    )
    ctrl_path = (path.parent / root.string("controller")).resolve()
    if not ctrl_path.exists():
        raise root.error("controller", f"controller file {ctrl_path} not found")
    controller = load_controller(ctrl_path)
    if root.has("rt"):
        rt = root.section("rt")
        rt.reject_unknown(("enabled", "priority", "lock_memory", "cpus", "freeze_gc"))
        controller = dataclasses.replace(
            controller,
            rt=RtSettings(
                enabled=rt.boolean("enabled", False),
                priority=rt.integer("priority", 80, lo=1, hi=99),
                lock_memory=rt.boolean("lock_memory", True),
                cpus=tuple(rt.raw("cpus", [])),
                freeze_gc=rt.boolean("freeze_gc", True),
            ),
        )
    if root.has("scheduler"):
        sch = root.section("scheduler")
        sch.reject_unknown(("overrun_policy", "max_consecutive_overruns"))
        base = controller.scheduler
        controller = dataclasses.replace(
            controller,
            scheduler=dataclasses.replace(
                base,
                overrun_policy=OverrunPolicy(
                    sch.string(
                        "overrun_policy", base.overrun_policy.value, choices=("skip", "catch_up")
                    )
                ),
                max_consecutive_overruns=sch.integer(
                    "max_consecutive_overruns", base.max_consecutive_overruns, lo=1, hi=10_000
                ),
            ),
        )
    hal = root.section("hal")
    hal.string("backend", choices=("sim", "zenoh", "can"))
    z = root.section("zenoh") if root.has("zenoh") else Section({}, path, "zenoh")
    z.reject_unknown(("listen", "auth"))
    listen = z.raw("listen", [DEFAULT_RUNTIME_ENDPOINT])
    if not isinstance(listen, list) or not all(isinstance(e, str) for e in listen):
        raise z.error("listen", f"expected a list of endpoints, got {listen!r}")
    extra = zenoh_auth(z.section("auth"), path) if z.has("auth") else {}
    return RunConfig(
        file=str(path),
        controller=controller,
        crane_id=root.string("crane_id", "hmf1"),
        clock=root.string("clock", "realtime", choices=("realtime", "simulated")),
        hal=hal,
        zenoh_listen=listen,
        zenoh_extra=extra,
    )
