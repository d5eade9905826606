"""The ``rig`` command line.

Each subcommand lives in its own module with a ``register(subparsers)`` function that adds its
parser and sets ``func``; heavy imports happen inside the handlers so ``rig --help`` stays fast.
Every :class:`rig.core.errors.RigError` becomes one line on stderr and exit status 2; Ctrl-C
exits 130.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import sys
from collections.abc import Sequence
from types import ModuleType

import sim.cli
from rig import __version__
from rig.cli import diagnose, export, fit, predict, report, run
from rig.core.errors import RigError

_PATH_ERRNOS = frozenset({errno.ENAMETOOLONG, errno.ENOTDIR, errno.EISDIR, errno.EACCES,
                          errno.EPERM, errno.EROFS, errno.ENOENT, errno.ENOSPC})

# Modules that register a subcommand, in the order a user meets them (``rig --help`` lists them
# so): run a campaign, export its log, fit, predict, report, diagnose; the simulated rig last.
# Add one entry per new command (plain imports, so the layers contract sees them).
COMMANDS: tuple[ModuleType, ...] = (run, export, fit, predict, report, diagnose, sim.cli)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="rig",
        description="Damper dynamometer: run, fit, simulate and diagnose MR damper tests.",
        epilog="'rig COMMAND --help' describes each command.",
    )
    parser.add_argument("--version", action="version", version=f"rig {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rig`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except RigError as err:
        print(f"rig: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rig: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (``rig ... | head``): stop quietly, like SIGPIPE
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as err:
        # a path the user gave that the system refuses (a name too long, a file where a
        # folder is needed, no permission): one line naming it, like every other user mistake
        if err.errno not in _PATH_ERRNOS or err.filename is None:
            raise
        name = os.fsdecode(err.filename)
        shown = name if len(name) <= 80 else name[:60] + "..." + name[-10:]
        print(f"rig: error: {shown}: {err.strerror}", file=sys.stderr)
        return 2
    return int(rc or 0)


def entry() -> None:
    """The console script: :func:`main`, then exit with its status.

    Once the command has returned (the rig left safe, the summary printed) the process only
    exits: a Ctrl-C or SIGTERM still arriving then (the tail of a burst) is ignored, so it cannot
    turn a clean exit into a death by signal.
    """
    import signal

    from rig.engine import TERMINATING_SIGNALS

    rc = main()
    for sig in TERMINATING_SIGNALS:
        with contextlib.suppress(OSError, ValueError):
            signal.signal(sig, signal.SIG_IGN)
    sys.exit(rc)


if __name__ == "__main__":  # pragma: no cover
    entry()
