"""The `crane` command line: one entry point, a sub-command per job."""

from __future__ import annotations

import argparse
import sys

COMMANDS = {
    "demo": "run the end-to-end demo and print its summary",
    "emulator": "run the plant emulator node, Zenoh or CAN (crane emulator --help)",
    "run": "run the controller runtime service from a run config (crane run --help)",
    "hil": "emulator and runtime as separate processes, supervised (crane hil --help)",
    "sim": "the whole loop in one process, lockstep, as fast as the CPU allows",
    "path": "start or stop a path on the running runtime (crane path start NAME|FILE, path stop)",
    "estop": "emergency stop: all valves neutral at once, latched",
    "reset": "clear a latched fault or e-stop",
    "status": "state, path, progress, faults, loop timing (--watch to follow)",
    "paths": "the paths the runtime knows",
    "plot": "PNG figures of a run folder (crane plot RUN_DIR)",
    "doctor": "report this machine's real-time and CAN capabilities",
    "reproduce": "run the seed's scenarios on the emulator and print the comparison table",
}
CLIENT_COMMANDS = ("path", "estop", "reset", "status", "paths")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="crane", description="Loader crane controller runtime")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, text in COMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        parser.parse_args(argv)  # prints help or the usage error (exit 0 / 2)
        return 2
    command, rest = argv[0], argv[1:]
    if command == "demo":
        from runtime.apps.demo import main as demo

        return demo()
    if command in CLIENT_COMMANDS:
        from runtime.apps.client import main as client

        return client(command, rest)
    if command == "sim":
        from runtime.apps.sim_command import main as sim

        return sim(rest)
    if command == "plot":
        from runtime.apps.plot import main as plot

        return plot(rest)
    if command == "reproduce":
        from runtime.experiments.reproduce import main as reproduce

        return reproduce(rest)
    if command == "doctor":
        from runtime.apps.doctor import main as doctor

        return doctor(rest)
    if command == "hil":
        from runtime.apps.hil import main as hil

        return hil(rest)
    if command == "run":
        from runtime.service.runtime_service import main as run

        return run(rest)
    if command == "emulator":
        from plant_emulator.node import main as emulator

        return emulator(rest)
    return 2


if __name__ == "__main__":
    sys.exit(main())
