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
