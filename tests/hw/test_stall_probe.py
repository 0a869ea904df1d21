"""The servo benchmark's stall probe sees a stop of its process as long as the stop lasted
(a lower bound, no timed upper bound), and reports nothing once it has ended."""
import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from _timing import StallProbe  # noqa: E402


def test_probe_sees_a_stop_as_long_as_it_lasted():
    with StallProbe() as probe:
        probe.reset()                                  # the probe is looping once entered
        pid = probe._proc.pid
        os.kill(pid, signal.SIGSTOP)                   # what a host stall does to every process
        time.sleep(0.05)
        os.kill(pid, signal.SIGCONT)
        deadline = time.monotonic() + 10.0             # its next wake-up measures the oversleep
        while probe.worst() < 0.05 - 1e-3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert probe.worst() >= 0.05 - 1e-3           # the wake-ups around the stop are >= 50 ms apart
    assert probe.worst() != probe.worst()              # nan once stopped: no stale figure
