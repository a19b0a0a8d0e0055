"""Zenoh session configuration shared by the runtime, the emulator node and the CLI.

Peer mode with multicast scouting off and explicit endpoints, as BUSES.md recommends: one side
listens (``tcp/127.0.0.1:<port>`` for a single host), the others connect. Nothing leaves
loopback unless a deployment config names another endpoint.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from config import Section

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"  # the emulator node listens here
DEFAULT_RUNTIME_ENDPOINT = "tcp/127.0.0.1:7450"  # the runtime listens here for operators


def zenoh_config(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    extra: dict | None = None,
):
    """A zenoh.Config in peer mode without multicast scouting, with the given endpoints.

    ``extra`` maps config paths to JSON values (for example the access-control or TLS
    sections of a deployment).
    """
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    for path, value in (extra or {}).items():
        cfg.insert_json5(path, json.dumps(value))
    return cfg


def key(crane_id: str, *parts: str) -> str:
    """Every key expression starts with crane/<crane_id>/ (ARCHITECTURE.md)."""
    if not crane_id or "/" in crane_id or "*" in crane_id:
        raise ValueError(f"crane id {crane_id!r} must be a non-empty name without '/' or '*'")
    return "/".join(("crane", crane_id, *parts))


def zenoh_auth(sec: Section, base: Path) -> dict:
    """Zenoh user/password authentication: this side's identity and the allowed peers."""
    sec.reject_unknown(("user", "password_file", "dictionary_file"))
    pw_file = (base.parent / sec.string("password_file")).resolve()
    dict_file = (base.parent / sec.string("dictionary_file")).resolve()
    for k, f in (("password_file", pw_file), ("dictionary_file", dict_file)):
        if not f.exists():
            raise sec.error(k, f"file {f} not found")
    return {
        "transport/auth/usrpwd/user": sec.string("user"),
        "transport/auth/usrpwd/password": pw_file.read_text().strip(),
        "transport/auth/usrpwd/dictionary_file": str(dict_file),
    }
