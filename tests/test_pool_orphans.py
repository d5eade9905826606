"""A killed parent does not leave its pool's worker processes behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

CHILD = r"""
import os, sys
from rig.executor import PoolExecutor

def pid(_):
    return os.getpid()

if __name__ == "__main__":
    ex = PoolExecutor(2)
    ex.start()
    done = sorted({r for _i, r, _e in ex.run(pid, range(8))})
    # every worker the pool started, not only those that happened to take a task
    pids = sorted(set(ex._pool._processes) | set(done))
    print(" ".join(map(str, pids)), flush=True)
    sys.stdin.read()  # wait to be killed
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie no one reaps yet counts as gone
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_end_when_their_parent_is_killed(tmp_path, sig) -> None:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    workers: list[int] = []
    with subprocess.Popen([sys.executable, str(script)], stdin=subprocess.PIPE,
                          stdout=subprocess.PIPE, text=True) as proc:
        try:
            assert proc.stdout is not None
            line = proc.stdout.readline()  # the event: the workers have run tasks
            workers = [int(p) for p in line.split()]
            assert len(workers) == 2 and proc.pid not in workers
            assert all(_alive(p) for p in workers)
            proc.send_signal(sig)
            proc.wait(timeout=30)
            # the workers poll their parent every PARENT_POLL_S; 30 s is a bound, not a race
            deadline = time.monotonic() + 30.0
            while any(_alive(p) for p in workers) and time.monotonic() < deadline:
                time.sleep(0.1)
            assert not any(_alive(p) for p in workers), f"workers left behind: {workers}"
        finally:
            if proc.poll() is None:
                proc.kill()
            for p in workers:
                if _alive(p):
                    os.kill(p, signal.SIGKILL)
