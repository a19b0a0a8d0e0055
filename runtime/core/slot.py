"""Non-blocking hand-over from operator threads to the control loop.

``LatestValueSlot`` holds at most one pending item: ``put`` replaces whatever is pending and
``take`` empties the slot. Both are single operations on a ``deque(maxlen=1)``, which CPython
performs atomically, so the loop never waits on a lock that a non-RT thread holds. An item
replaced before the loop took it is handed to ``on_superseded`` so its sender gets an answer.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any


class LatestValueSlot:
    def __init__(self, on_superseded: Callable[[Any], None] | None = None) -> None:
        self._box: deque = deque(maxlen=1)
        self._on_superseded = on_superseded
        self._put_lock = threading.Lock()  # serialises writers only; the loop never takes it

    def put(self, item: Any) -> None:
        with self._put_lock:
            old = self.take()
            self._box.append(item)
        if old is not None and self._on_superseded is not None:
            self._on_superseded(old)

    def withdraw(self, match: Callable[[Any], bool]) -> bool:
        """Remove the pending item if ``match`` says it is the one; False if already taken."""
        with self._put_lock:  # no writer can append meanwhile; the loop may still take it
            try:
                item = self._box[0]
            except IndexError:
                return False
            if not match(item):
                return False
            try:
                self._box.remove(item)
            except ValueError:  # the loop took it between the look and the removal
                return False
            return True

    def take(self) -> Any:
        try:
            return self._box.popleft()
        except IndexError:
            return None


class Reply:
    """The answer to one request, filled by the loop at a tick boundary, awaited elsewhere."""

    def __init__(self) -> None:
        self._done = threading.Event()
        self.ok = False
        self.message = ""
        self.data: dict = {}

    def set(self, ok: bool, message: str = "", data: dict | None = None) -> None:
        self.ok = ok
        self.message = message
        self.data = data or {}
        self._done.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._done.wait(timeout)

    @property
    def done(self) -> bool:
        return self._done.is_set()
