"""``rig sim ...``: the simulated rig on its own (serve devices, record campaigns)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    """Add ``rig sim`` and its subcommands."""
    p: argparse.ArgumentParser = sub.add_parser("sim", help="the simulated rig on its own")
    simsub = p.add_subparsers(dest="sim_command", metavar="SIMCOMMAND", required=True)
    # Subcommands register here: record (physics), serve (device emulators).
    _ = simsub
