"""Shared helpers of the transport tests (a module of its own, imported by a unique name)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "hw"))          # hwkit: the hardware tests' helpers

import hw_interfaces.transports  # noqa: E402,F401 - registers the backends

STALE_PERIODS = 2000
WATCHDOG_PERIODS = 500


def tolerant(arm):
    """Loosen the stale-data and watchdog windows of `arm` for a shared CI machine."""
    arm.safety.config = replace(arm.safety.config, stale_periods=STALE_PERIODS,
                                watchdog_periods=WATCHDOG_PERIODS)
    return arm


class PeerProcess:
    """A loopback peer as a child process (`start()` launches it and waits for its READY):
    the wire faults of the conformance tests."""

    proc: subprocess.Popen | None = None

    def start(self) -> None:
        raise NotImplementedError

    def stop_answering(self) -> None:
        self.proc.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        self.proc.send_signal(signal.SIGCONT)

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.kill()
            self.proc.wait(timeout=5)

    def restart(self) -> None:
        """Kill and start again (a new process: a new session or participant, disabled)."""
        self.kill()
        self.start()


class ServerProcess(PeerProcess):
    """`python -m hw_interfaces.transports.irep_server` as a child process."""

    def __init__(self, *args: str, port: int = 0, duration: float = 60.0) -> None:
        self.args = args
        self.duration = duration
        self.port = port
        self.proc = None
        self.start()

    def start(self) -> None:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hw_interfaces.transports.irep_server", "--port",
             str(self.port), "--duration", str(self.duration), *self.args],
            stdout=subprocess.PIPE, text=True, cwd=str(ROOT), env=env)
        line = self.proc.stdout.readline()
        if not line.startswith("READY"):
            self.proc.kill()
            raise RuntimeError(f"irep_server did not start: {line!r}")
        self.port = int(line.split()[1])

