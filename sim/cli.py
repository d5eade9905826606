"""``rig sim ...``: the simulated rig on its own (serve devices, record campaigns)."""

from __future__ import annotations

import argparse
from types import ModuleType
from typing import Any

from sim import record, serve

# Modules that add a ``rig sim`` subcommand with ``register(simsub)``; one line each.
SIM_COMMANDS: tuple[ModuleType, ...] = (record, serve)


def register(sub: Any) -> None:
    """Add ``rig sim`` and its subcommands."""
    p: argparse.ArgumentParser = sub.add_parser(
        "sim", help="the simulated rig on its own",
        description="The simulated rig on its own: 'rig sim record' writes a campaign straight "
        "from the physics plant as recording CSVs (with the true parameters in their "
        "metadata), 'rig sim serve' runs the simulated servo drive, DAQ and coil supply for "
        "your own client. 'rig run' without --rig starts the same devices by itself.",
    )
    simsub = p.add_subparsers(dest="sim_command", metavar="SIMCOMMAND", required=True)
    for module in SIM_COMMANDS:
        module.register(simsub)
