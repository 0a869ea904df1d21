"""Interleaved timing: ours and each anchor take turns, so that load on a shared machine
hits every side alike; the figure is the median over the rounds.

    times, outs = interleaved({"ours": f, "anchor": g}, rounds=15, warmup=1)
    cpu = times.cpu                       # the same rounds in CPU seconds of this thread

Each callable takes the round index r (0..rounds-1, or -1 .. -warmup for the warm-up
calls, which are not timed) and returns its output; the order of the sides is rotated
every round. ``times[name]`` is an array of wall seconds per round (``times.cpu[name]``
the thread's CPU seconds: on a loaded machine wall time also counts what the scheduler
gave to others; targets are judged on wall time, CPU time is printed beside),
``outs[name]`` the outputs of the timed rounds.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np


class Times(dict):
    """name -> wall seconds per round; ``cpu``: name -> CPU seconds of this thread per round."""

    cpu: dict


def interleaved(fns: dict[str, Callable[[int], object]], rounds: int,
                warmup: int = 1) -> tuple[Times, dict[str, list]]:
    """Wall (and CPU) time (s) of every side per round, sides interleaved and their order rotated."""
    names = list(fns)
    for w in range(warmup):
        for name in names:
            fns[name](-1 - w)
    times = Times({n: np.empty(rounds) for n in names})
    times.cpu = {n: np.empty(rounds) for n in names}
    outs: dict[str, list] = {n: [] for n in names}
    for r in range(rounds):
        k = r % len(names)
        for name in names[k:] + names[:k]:
            c0, t0 = time.thread_time(), time.perf_counter()
            out = fns[name](r)
            times[name][r] = time.perf_counter() - t0
            times.cpu[name][r] = time.thread_time() - c0
            outs[name].append(out)
    return times, outs


def median_ratio(anchor: np.ndarray, ours: np.ndarray) -> float:
    """median(anchor) / median(ours)."""
    return float(np.median(anchor) / np.median(ours))


def load_average() -> float:
    """The 1-minute load average (how busy the machine was)."""
    import os
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:  # pragma: no cover
        return float("nan")


def _probe_loop(period: float, worst, stop, ready, realtime: bool) -> None:
    """The probe process: sleep `period` s at a time, keep the largest oversleep (s): the
    time between two wake-ups less the period."""
    import os
    if realtime:                                    # below any servo thread, above every normal task
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except (AttributeError, OSError):           # pragma: no cover
            pass
    last = time.perf_counter()
    ready.set()
    while not stop.is_set():                        # wake-up to wake-up: no instant left out
        time.sleep(period)
        now = time.perf_counter()
        if now - last - period > worst.value:
            worst.value = now - last - period
        last = now


class StallProbe:
    """What the machine took from every process at once, seen from outside the benchmark.

    A separate process sleeps `period` s (1 ms) at a time and keeps its largest oversleep:
    ~0.1 ms on an idle machine, tens of ms while the host stalls the VM. It shares no GIL
    and no thread with the process timed, and costs it nothing but a core's 1-2 % (the
    probe's wake-ups). With `realtime` it asks for SCHED_FIFO priority 1 (below a servo
    thread, above every time-shared task), so the load of other processes does not
    count as a stall. A servo run that fails while the probe saw a stall as long as the
    data's age was stopped by the machine; one that fails without it, by the code.

        with StallProbe() as probe:
            probe.reset(); run(); print(probe.worst())     # seconds
    """

    def __init__(self, period: float = 1e-3, realtime: bool = False) -> None:
        import multiprocessing
        ctx = multiprocessing.get_context("spawn")          # no copy of the parent's threads
        self._worst = ctx.Value("d", 0.0, lock=False)
        self._stop, self._ready = ctx.Event(), ctx.Event()
        self._proc = ctx.Process(target=_probe_loop, args=(float(period), self._worst, self._stop, self._ready, bool(realtime)),
                                 name="stall-probe", daemon=True)

    def __enter__(self) -> "StallProbe":
        self._proc.start()
        if not self._ready.wait(timeout=30.0):             # pragma: no cover
            self.__exit__()
            raise RuntimeError("the stall probe process did not start within 30 s")
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._proc.join(timeout=1.0)
        if self._proc.is_alive():                           # pragma: no cover
            self._proc.kill()

    def reset(self) -> None:
        """Start a new window: forget the stalls seen so far."""
        self._worst.value = 0.0

    def worst(self) -> float:
        """The largest oversleep (s) of the probe since the last reset; nan if it is not running."""
        return float(self._worst.value) if self._proc.is_alive() else float("nan")
