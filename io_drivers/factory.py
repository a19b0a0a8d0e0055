"""Build the HAL a run config asks for, by the backend's registered name.

Backends are registered the way python-can registers its interfaces: an entry point in the
``crane_runtime.hal`` group names a ``from_config(sec, ctx)`` function (pyproject.toml), so a
backend of another package plugs in without a change here, and loading one imports only that
backend (the emulator is loaded only when ``sim`` is chosen). Each backend parses its own
section and raises a ConfigError naming the file and the key before it opens anything.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from config import Section
from contracts.hal import Hal, HalContext

GROUP = "crane_runtime.hal"


def backends() -> dict:
    """Registered backend name -> its entry point."""
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def make_hal(sec: Section, ctx: HalContext | None = None) -> Hal:
    """The HAL of the run config's ``hal:`` section; errors name the file and key."""
    known = backends()
    backend = sec.string("backend", choices=tuple(sorted(known)))
    try:
        build = known[backend].load()
    except ModuleNotFoundError as exc:  # e.g. the sim backend without the emulator extra
        raise sec.error(
            "backend",
            f"backend {backend!r} cannot be loaded here: {exc} "
            "(the sim backend needs pip install 'crane-runtime[emulator]')",
        ) from None
    return build(sec, ctx or HalContext())
