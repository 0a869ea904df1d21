"""A study's worker processes die with it: SIGKILL of a real `palpate study` process
leaves no worker behind, through prctl(PR_SET_PDEATHSIG) and through the polling
fallback (palpation.app.parent_watch)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")

TIMEOUT = 30.0     # s: generous under load; a surviving worker never passes however long we wait


def _stat(pid: int) -> tuple[str, int] | None:
    """(state letter, parent pid) of a process, None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = _stat(int(d.name))
            if st is not None and st[1] == pid and st[0] != "Z":
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"        # a zombie has exited, only not yet reaped


def _wait(predicate, timeout: float = TIMEOUT) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def _kill_all(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_sigkill_of_palpate_study_leaves_no_worker(tmp_path):
    cmd = [sys.executable, "-c", "import sys; from palpation.app.cli import main; sys.exit(main())",
           "study", "--protocol", "paper-discrete", "--runs", "400", "--algorithms", "aas", "--workers", "2",
           "--out", str(tmp_path / "study"), "--no-progress"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    workers: list[int] = []
    try:
        assert _wait(lambda: len(_children(proc.pid)) >= 2, timeout=120.0), "the study never started 2 workers"
        workers = _children(proc.pid)
        assert _wait(lambda: any((tmp_path / "study" / "runs").glob("*.json")), timeout=120.0)  # computing
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=TIMEOUT)
        assert _wait(lambda: not any(_alive(w) for w in workers)), \
            f"workers {[w for w in workers if _alive(w)]} outlived the killed study"
    finally:
        proc.kill()
        _kill_all(workers)


FALLBACK = textwrap.dedent("""
    import multiprocessing as mp, os, sys, time
    from palpation.app.parent_watch import die_with_parent

    def worker(parent):
        assert die_with_parent(parent, use_prctl={use_prctl}) == {how!r}
        print(os.getpid(), flush=True)            # watched from here on
        while True:
            time.sleep(0.1)

    if __name__ == "__main__":
        p = mp.get_context("fork").Process(target=worker, args=(os.getpid(),))
        p.start()
        time.sleep(600)
""")


@pytest.mark.parametrize("use_prctl, how", [(True, "pdeathsig"), (False, "poll")])
def test_a_watched_worker_exits_when_its_parent_is_killed(tmp_path, use_prctl, how):
    script = tmp_path / "parent.py"
    script.write_text(FALLBACK.format(use_prctl=use_prctl, how=how))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = None
    try:
        child = int(proc.stdout.readline())      # printed by the worker once it is watched
        assert _alive(child)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=TIMEOUT)
        assert _wait(lambda: not _alive(child)), f"worker {child} outlived its parent ({how})"
    finally:
        proc.kill()
        if child is not None:
            _kill_all([child])
