"""Fork server of the crash test: imports rig once, then forks one ``rig run`` per request.

A fresh interpreter costs seconds (numpy, scipy, numba, h5py, pymodbus); forking one that has
them loaded costs milliseconds, so the crash test can afford many trials. Each child is a real
``rig run`` (``rig.cli.main``) in its own process, which the test SIGKILLs.

Protocol, one JSON object per line on stdin, one answer per line on stdout::

    {"op": "run", "argv": [...], "cwd": DIR, "out": FILE}  ->  {"pid": PID}
    {"op": "wait", "pid": PID}                              ->  {"code": C, "signal": S}
    {"op": "quit"}                                          ->  (exits)
"""

from __future__ import annotations

import json
import os
import sys
import threading
import traceback


def _warm() -> None:
    """Load everything a run needs (compiled kernels included) before the first fork."""
    import numpy as np

    import rig.cli
    import rig.cli.run
    import rig.engine
    import rig.log
    from rig.analysis.online import fit_cycle
    from sim.physics.plant import PhysicsPlant

    p = PhysicsPlant()
    p.set_drive(0.01, 3.0, True)
    b = p.run(np.arange(1, 1668) / 5000.0)
    fit_cycle(b.t, b.x_m, b.F_N, 3.0)
    rig.cli.build_parser()


def _child(cmd: dict) -> None:
    rc = 99
    try:
        os.chdir(cmd["cwd"])
        fd = os.open(cmd["out"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        from rig.cli import main

        rc = main(cmd["argv"])
    except SystemExit as err:
        rc = err.code if isinstance(err.code, int) else 1
    except BaseException:
        traceback.print_exc()
        rc = 98
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)


def main() -> None:
    """Serve requests until ``quit`` or end of input."""
    _warm()
    for line in sys.stdin:
        cmd = json.loads(line)
        if cmd["op"] == "run":
            if threading.active_count() != 1:
                raise RuntimeError("fork server must be single-threaded")
            pid = os.fork()
            if pid == 0:
                _child(cmd)
            print(json.dumps({"pid": pid}), flush=True)
        elif cmd["op"] == "wait":
            _, status = os.waitpid(cmd["pid"], 0)
            sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else 0
            code = os.WEXITSTATUS(status) if os.WIFEXITED(status) else -1
            print(json.dumps({"code": code, "signal": sig}), flush=True)
        elif cmd["op"] == "quit":
            break


if __name__ == "__main__":
    main()
