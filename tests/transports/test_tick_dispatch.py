"""TickDispatcher: the tick callback's own thread, shared by the IREP and ROS 2 transports."""
from __future__ import annotations

import threading
import time

import numpy as np

from hw_interfaces.backend import Tick
from hw_interfaces.transports.tick_dispatch import TickDispatcher


def _tick(k: int) -> Tick:
    return Tick(float(k), np.full(2, float(k)), np.zeros(2), np.zeros(6))


def _wait(pred, timeout: float = 10.0) -> bool:
    t_end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > t_end:
            return False
        time.sleep(0.001)
    return True


def test_ticks_reach_the_callback_in_order_on_another_thread_and_errors_do_not_stop_it():
    seen, threads = [], set()

    def cb(tick: Tick) -> None:
        threads.add(threading.current_thread().name)
        if tick.t == 3.0:
            raise RuntimeError("a bad tick")
        seen.append(tick.t)

    d = TickDispatcher("test-ticks")
    d.set_callback(cb)
    d.start()
    try:
        d.put(_tick(0), _tick(1))
        for k in range(2, 200):
            d.put(_tick(k))
        assert _wait(lambda: len(seen) == 199)
    finally:
        d.stop()
    assert seen == [float(k) for k in range(200) if k != 3]
    assert threads == {"test-ticks"}
    assert d.n_callback_errors == 1 and str(d.last_callback_error) == "a bad tick"


def test_put_never_waits_for_a_slow_callback_and_stop_drops_the_queue():
    release, calls = threading.Event(), []

    def slow(tick: Tick) -> None:
        calls.append(tick.t)
        release.wait(5.0)

    d = TickDispatcher("slow-ticks", maxlen=50)
    d.set_callback(slow)
    d.start()
    d.put(_tick(0))
    assert _wait(lambda: calls == [0.0])
    producer = threading.Thread(target=lambda: [d.put(_tick(k)) for k in range(1, 1000)])
    producer.start()                          # the callback is stuck in tick 0 meanwhile
    producer.join(10.0)
    assert not producer.is_alive()            # put only appends
    release.set()
    d.stop()
    n = len(calls)
    d.put(_tick(5000))
    time.sleep(0.1)
    assert len(calls) == n and 5000.0 not in calls   # nothing after stop
    assert n <= 1 + 50                                # the queue kept at most maxlen
