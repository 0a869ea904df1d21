"""Tick callbacks on a thread of their own, off a transport's receive thread.

The safety layer holds its lock while it waits for the arm to confirm a command (an
IREP ACK, a ROS 2 operating_state), and that confirmation arrives on the receive
thread: if the receive thread ran the tick callback, it would wait for that lock and
the confirmation would never be read. A transport whose confirmations share the
receive thread with its joint states therefore hands each tick to a `TickDispatcher`:

    ticks = TickDispatcher("irep-udp-ticks")
    ticks.start()
    ticks.set_callback(safety_on_tick)
    ticks.put(tick)          # from the receive thread: never blocks on the callback
    ticks.stop()             # ticks still queued are dropped

Ticks reach the callback in the order they were put; a callback that raises is counted
(`n_callback_errors`, `last_callback_error`) and the next ticks still come. When the
callback falls behind by more than `maxlen` ticks the oldest are dropped.
"""
from __future__ import annotations

import threading
from collections import deque
from typing import Optional

from ..backend import Tick, TickCallback


class TickDispatcher:
    """A queue of ticks and the thread that passes them to the callback (see the module
    docstring). `name`: the thread's name; `maxlen`: ticks kept while the callback lags."""

    def __init__(self, name: str, maxlen: int = 10000) -> None:
        self.name = name
        self.n_callback_errors = 0
        self.last_callback_error: Optional[BaseException] = None
        self._cb: Optional[TickCallback] = None
        self._ticks: deque[Tick] = deque(maxlen=maxlen)
        self._cond = threading.Condition()
        self._thread: Optional[threading.Thread] = None
        self._running = False

    def set_callback(self, cb: Optional[TickCallback]) -> None:
        """The callback of the next ticks (None: they are dropped)."""
        self._cb = cb

    def put(self, *ticks: Tick) -> None:
        """Queue `ticks` for the callback (any thread; returns at once)."""
        if ticks:
            with self._cond:
                self._ticks.extend(ticks)
                self._cond.notify()

    def start(self) -> None:
        """Start the dispatch thread (idempotent)."""
        if self._thread is None:
            self._running = True
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the dispatch thread, waiting up to `timeout` s for the callback running
        now; ticks still queued are dropped. No callback is called after this returns
        (unless it is called from the callback itself)."""
        self._running = False
        with self._cond:
            self._ticks.clear()
            self._cond.notify_all()
        th = self._thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout=timeout)
        self._thread = None

    def _run(self) -> None:
        while self._running:
            with self._cond:
                if not self._ticks:
                    self._cond.wait(0.05)
                batch = list(self._ticks)
                self._ticks.clear()
            for tick in batch:
                cb = self._cb
                if cb is None or not self._running:
                    break
                try:
                    cb(tick)
                except Exception as exc:  # noqa: BLE001 - the next ticks must still come
                    self.n_callback_errors += 1
                    self.last_callback_error = exc
