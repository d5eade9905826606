"""The whole simulated rig: every emulator on one plant and clock, and a rig config to reach them.

:func:`start_simulated_rig` is the one entry point (``rig run`` on the simulated rig, the tests,
``rig sim serve``)::

    with start_simulated_rig(sim_config, speed="max") as sim:
        devices = rig.wiring.open_rig(sim.config)   # the same drivers as on the real dyno
        ...

It starts the servo drive (pymodbus on 127.0.0.1 or on a pseudo-terminal), the DAQ and the
supply (pseudo-terminals behind symlinks in a private temporary directory), and returns a
:class:`SimulatedRig` whose ``config`` is the base rig config with its links pointed at them.
Leaving the ``with`` block (or :meth:`SimulatedRig.close`) stops every thread, closes every
port and removes the directory.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import cast

from rig.core.config import RigConfig, RtuLink, TcpLink, default_rig_config
from sim.config import SimConfig
from sim.devices.actuator import ActuatorEmulator
from sim.devices.daq import DaqEmulator
from sim.devices.pty import PtyPort
from sim.devices.supply import SupplyEmulator
from sim.devices.tcpbridge import TcpBridge
from sim.devices.world import SimWorld, Speed, VirtualClock
from sim.plant import Plant, SimplePlant

__all__ = ["SimulatedRig", "start_simulated_rig"]


class SimulatedRig:
    """The running emulators; use as a context manager."""

    def __init__(self, config: RigConfig, world: SimWorld, actuator: ActuatorEmulator,
                 daq: DaqEmulator, supply: SupplyEmulator, directory: Path) -> None:
        self.config = config
        self.world = world
        self.actuator = actuator
        self.daq = daq
        self.supply = supply
        self.directory = directory
        self.supply_bridge: TcpBridge | None = None   # the supply on LAN (link = "tcp")
        self._closed = False

    @property
    def plant(self) -> Plant:
        """The plant every emulator drives."""
        return self.world.plant

    def describe(self) -> list[str]:
        """How to reach each device, one line each."""
        a = self.config.actuator
        if isinstance(a.link, TcpLink):
            act = f"Modbus TCP {a.link.host}:{a.link.port}, unit {a.unit_id}"
        else:
            act = f"Modbus RTU {a.link.url}, unit {a.unit_id}"
        return [
            f"actuator  {act}",
            f"daq       serial {self.config.daq.port.url} -> {self.daq.port.tty_name}",
            f"supply    serial {self.config.supply.port.url} -> {self.supply.port.tty_name}"
            if self.supply_bridge is None else
            f"supply    LAN {self.config.supply.port.url} (raw SCPI socket)",
        ]

    def errors(self) -> list[BaseException]:
        """Exceptions the emulator threads ran into (empty when all is well)."""
        bridge = None if self.supply_bridge is None else self.supply_bridge.error
        return [e for e in (self.actuator.error, self.daq.error, self.supply.error, bridge)
                if e is not None]

    def close(self) -> None:
        """Stop every emulator and remove the temporary directory."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.supply_bridge is not None:
                self.supply_bridge.close()
            self.daq.close()
        finally:
            try:
                self.supply.close()
            finally:
                try:
                    self.actuator.close()
                finally:
                    shutil.rmtree(self.directory, ignore_errors=True)

    def __enter__(self) -> SimulatedRig:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def remove_stale_directories(root: Path | None = None) -> list[Path]:
    """Delete ``rig-sim-*`` folders whose owner process is gone (killed without cleaning up).

    Each simulated rig writes its process id to ``owner.pid`` in its folder; a folder whose
    owner no longer runs is removed. Folders without the file, or of a live process, are kept.
    """
    removed = []
    for d in Path(root or tempfile.gettempdir()).glob("rig-sim-*"):
        try:
            pid = int((d / "owner.pid").read_text(encoding="ascii"))
        except (OSError, ValueError):
            continue
        try:
            os.kill(pid, 0)
            continue  # alive (or not ours to signal): keep
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed


def start_simulated_rig(sim_config: SimConfig | None = None, plant: Plant | None = None,
                        speed: Speed | None = None, *, rig_config: RigConfig | None = None,
                        record_truth: bool = False) -> SimulatedRig:
    """Start every emulator and return the running rig.

    ``plant`` defaults to :class:`sim.plant.SimplePlant`; any :class:`sim.plant.Plant` works.
    ``speed`` overrides ``sim_config.devices.speed`` (``"max"``, ``"realtime"`` or a factor).
    ``rig_config`` is the base config (register map, calibration, limits...; default: the
    embedded simulated rig); only its links are replaced. ``record_truth`` makes the DAQ
    emulator keep the true sensor values of every frame (``sim.daq.truth``), for tests.
    """
    sim_config = sim_config or SimConfig()
    base = rig_config or default_rig_config()
    devices = sim_config.devices
    if plant is not None and type(plant).__module__ == "sim.physics.plant":
        # compile (or load) the plant's kernels here, not in the DAQ emulator's thread, where
        # the compile would hold the GIL past every emulator's reply deadline
        from sim.physics.plant import warm_up as warm_up_plant

        warm_up_plant()
    clock = VirtualClock(cast(Speed, devices.speed) if speed is None else speed)
    world = SimWorld(plant if plant is not None else SimplePlant(), clock)
    remove_stale_directories()
    directory = Path(tempfile.mkdtemp(prefix="rig-sim-"))
    (directory / "owner.pid").write_text(f"{os.getpid()}\n", encoding="ascii")
    started: list[ActuatorEmulator | DaqEmulator | SupplyEmulator] = []
    try:
        actuator = ActuatorEmulator(base.actuator, world, devices.actuator, directory=directory)
        actuator.start()
        started.append(actuator)
        daq = DaqEmulator(PtyPort(directory / "daq"), world, base.daq.channels, devices.daq,
                          seed=sim_config.seed, record_truth=record_truth,
                          status_byte=base.daq.status_byte)
        started.append(daq)
        daq.start()
        supply = SupplyEmulator(PtyPort(directory / "supply"), world, devices.supply)
        started.append(supply)
        supply.start()
        bridge = None
        if devices.supply.link == "tcp":
            bridge = TcpBridge(supply.port.path)
            bridge.start()
    except BaseException:
        for emu in reversed(started):
            emu.close()
        shutil.rmtree(directory, ignore_errors=True)
        raise
    link: TcpLink | RtuLink
    if devices.actuator.link == "tcp":
        link = TcpLink(host=actuator.host, port=actuator.port)
    else:
        link = RtuLink(url=actuator.url, baudrate=115200)
    config = base.model_copy(update={
        "actuator": base.actuator.model_copy(update={"link": link}),
        "daq": base.daq.model_copy(update={
            "port": base.daq.port.model_copy(update={"url": str(daq.port.path)})}),
        "supply": base.supply.model_copy(update={
            "port": base.supply.port.model_copy(update={
                "url": str(supply.port.path) if bridge is None else bridge.url})}),
    })
    rig = SimulatedRig(config, world, actuator, daq, supply, directory)
    rig.supply_bridge = bridge
    return rig
