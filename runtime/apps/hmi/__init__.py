"""`crane hmi`: the operator HMI in the browser (runtime.apps.hmi.server)."""

from __future__ import annotations


def main(argv: list[str] | None = None) -> int:
    from runtime.apps.hmi.server import main as run  # starlette, uvicorn: the 'hmi' extra

    return run(argv)
