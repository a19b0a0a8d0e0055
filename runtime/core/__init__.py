"""The real-time core: clock, scheduler, chain, loop, supervisor, telemetry, replay.

Imports no emulator, numba, scipy or matplotlib (tests/test_layers.py checks it): this is
what runs on the controller."""
