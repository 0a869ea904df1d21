"""Worker processes that die with their parent.

SIGKILL (or an unhandled SIGTERM) of `palpate study` runs no cleanup, so the pool's
workers would live on, computing runs nobody collects. Each worker calls
`die_with_parent(parent_pid)` when it starts:

- Linux: prctl(PR_SET_PDEATHSIG, SIGKILL) through ctypes, so the kernel kills the worker
  the moment its parent dies (strictly: the parent's thread that forked it; the study's
  pool lives and dies inside one call on one thread);
- elsewhere, or if prctl fails: a daemon thread that polls os.getppid() every `POLL_S`
  seconds and exits the worker once it has been re-parented.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

__all__ = ["die_with_parent", "POLL_S"]

PR_SET_PDEATHSIG = 1          # <linux/prctl.h>
POLL_S = 0.5                  # s between parent checks of the fallback


def die_with_parent(parent_pid: int, use_prctl: bool = True) -> str:
    """Make this process exit when its parent `parent_pid` dies. Returns the mechanism:
    "pdeathsig" (Linux prctl) or "poll" (the fallback thread; also with use_prctl=False)."""
    if use_prctl and sys.platform.startswith("linux") and _set_pdeathsig():
        if os.getppid() != parent_pid:          # the parent died before prctl took effect
            os._exit(1)
        return "pdeathsig"
    threading.Thread(target=_watch, args=(parent_pid,), name="parent-watch", daemon=True).start()
    return "poll"


def _set_pdeathsig() -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(POLL_S)
    os._exit(1)
