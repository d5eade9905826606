"""``rig sim serve``: run the simulated devices on their own, for poking with other tools.

Starts the servo drive (Modbus TCP on 127.0.0.1, or RTU on a pseudo-terminal), the DAQ and the
supply (pseudo-terminals), all on one plant; prints how to reach each of them and writes a rig
config that points at them (``rig.toml`` in the devices' directory, or ``--write-rig-config``);
runs until Ctrl-C (or ``--duration``), then closes everything and removes the directory.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from sim.devices.world import Speed

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add ``rig sim serve``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "serve", help="run the simulated devices until Ctrl-C",
        description="Start the simulated actuator, DAQ and coil supply and print how to reach "
                    "them.")
    p.add_argument("--config", type=Path, metavar="SIM.toml",
                   help="sim config ([plant], [devices] with links and faults)")
    p.add_argument("--rig-config", type=Path, metavar="RIG.toml",
                   help="base rig config (register map, calibration, limits); default: the "
                        "embedded simulated rig")
    p.add_argument("--speed", default=None,
                   help="'realtime', 'max' (as fast as the DAQ is read) or a factor; default: "
                        "[devices] speed of --config, else 'realtime'")
    p.add_argument("--plant", choices=("physics", "simple"), default="physics",
                   help="the physics plant of sim.physics (default) or the simple NVEP plant")
    p.add_argument("--write-rig-config", type=Path, metavar="PATH",
                   help="also write the rig config that reaches the devices to PATH")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds instead of waiting for Ctrl-C")
    p.set_defaults(func=run)


def _speed(text: str | None) -> Speed:
    from rig.core.errors import InputError

    if text is None:
        return "realtime"
    if text == "max":
        return "max"
    if text == "realtime":
        return "realtime"
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value > 0.0:
        raise InputError(f"--speed: expected 'realtime', 'max' or a positive factor, "
                         f"got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    """Serve until interrupted; returns the exit status."""
    from rig.core.config import default_rig_config, dump_rig_config, load_rig_config
    from sim.config import SimConfig, load_sim_config
    from sim.devices.rig import start_simulated_rig
    from sim.plant import Plant, SimplePlant

    sim_config = load_sim_config(args.config) if args.config else SimConfig()
    speed = _speed(args.speed)
    if args.speed is None and "speed" in sim_config.devices.model_fields_set:
        speed = cast("Speed", sim_config.devices.speed)  # [devices] speed of SIM.toml
    base = load_rig_config(args.rig_config) if args.rig_config else default_rig_config()
    plant: Plant
    if args.plant == "physics":
        from sim.physics.plant import PhysicsPlant

        plant = PhysicsPlant(sim_config.plant, seed=sim_config.seed)
    else:
        plant = SimplePlant()
    import signal

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt  # SIGTERM and SIGHUP end like Ctrl-C: devices closed, folder gone

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, stop)
    with start_simulated_rig(sim_config, plant, speed, rig_config=base) as sim:
        try:  # a signal at any point after the start ends like Ctrl-C
            text = dump_rig_config(sim.config)
            rig_toml = sim.directory / "rig.toml"
            rig_toml.write_text(text, encoding="utf-8")
            if args.write_rig_config:
                args.write_rig_config.write_text(text, encoding="utf-8")
            clock = "as fast as the DAQ is read" if speed == "max" else f"speed {speed}"
            print(f"rig sim serve: simulated devices running ({clock}, {args.plant} plant)")
            for line in sim.describe():
                print(f"  {line}")
            print(f"  rig config: {args.write_rig_config or rig_toml}")
            print("Ctrl-C stops." if args.duration is None
                  else f"Stopping after {args.duration:g} s.")
            sys.stdout.flush()
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.1)
                errors = sim.errors()
                if errors:
                    print(f"rig sim serve: an emulator failed: {errors[0]!r}", file=sys.stderr)
                    return 1
        except KeyboardInterrupt:
            print("rig sim serve: interrupted")
        m = sim.actuator.model
        print(f"rig sim serve: final device state: supply setpoint {sim.supply.setpoint:g} A, "
              f"output {'on' if sim.supply.output else 'off'}; drive "
              f"{'enabled' if m.enabled else 'disabled'}, "
              f"{'running' if m.running or m.started else 'stopped'}, fault {m.fault_code}; "
              f"daq {'streaming' if sim.daq.streaming else 'stopped'}")
    print("rig sim serve: stopped; devices closed")
    return 0
