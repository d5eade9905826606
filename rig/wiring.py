"""The one place that opens ports: transports from a rig config, handed to the drivers.

Drivers never open anything themselves; these functions build the transports named in the rig
config (``serial.serial_for_url`` for the DAQ and the supply, a pymodbus ``ModbusTcpClient`` or
``ModbusSerialClient`` for the actuator), connect them, and return the driver. A link that
cannot be opened raises :class:`rig.core.errors.LinkError` naming the device and the address; the
vendor error is chained. Whether the other end is the dyno or its emulator is invisible here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from drivers.actuator import ModbusActuator
from drivers.daq import SerialDaq
from drivers.protocols import Actuator, CoilSupply, Daq
from drivers.supply import ScpiSupply
from rig.core.config import ActuatorConfig, RigConfig, SerialPortConfig, TcpLink
from rig.core.errors import DeviceError, LinkError

__all__ = ["RigDevices", "open_actuator", "open_daq", "open_rig", "open_serial", "open_supply"]


def open_serial(port: SerialPortConfig, timeout_s: float, device: str) -> Any:
    """An open pyserial port for ``port.url`` (a device path or any pyserial URL)."""
    import serial

    try:
        return serial.serial_for_url(
            port.url, baudrate=port.baudrate, bytesize=port.bytesize, parity=port.parity,
            stopbits=port.stopbits, timeout=timeout_s, write_timeout=timeout_s,
            exclusive=True,
        )
    except (serial.SerialException, OSError, ValueError) as err:
        raise LinkError(device, f"cannot open serial port {port.url}: {err}") from err


def _modbus_client(cfg: ActuatorConfig) -> Any:
    from pymodbus.client import ModbusSerialClient, ModbusTcpClient

    link = cfg.link
    if isinstance(link, TcpLink):
        return ModbusTcpClient(link.host, port=link.port, timeout=cfg.timeout_s,
                               retries=cfg.retries, reconnect_delay=0.0)
    return ModbusSerialClient(link.url, baudrate=link.baudrate, bytesize=link.bytesize,
                              parity=link.parity, stopbits=link.stopbits,
                              timeout=cfg.timeout_s, retries=cfg.retries,
                              reconnect_delay=0.0)


def open_actuator(config: RigConfig, *, name: str = "actuator") -> ModbusActuator:
    """Connect to the drive (Modbus TCP or RTU, as configured) and return its driver."""
    cfg = config.actuator
    link = cfg.link
    where = f"{link.host}:{link.port}" if isinstance(link, TcpLink) else link.url
    try:
        client = _modbus_client(cfg)
        ok = client.connect()
    except Exception as err:  # pymodbus/pyserial raise assorted types while connecting
        raise LinkError(name, f"cannot open Modbus link {where}: {err}") from err
    if not ok:
        client.close()
        raise LinkError(name, f"cannot connect to Modbus {link.kind.upper()} {where}")
    return ModbusActuator(client, cfg, config.limits, name=name)


def open_daq(config: RigConfig, *, name: str = "daq") -> SerialDaq:
    """Open the DAQ's serial port and return its driver."""
    port = open_serial(config.daq.port, config.daq.timeout_s, name)
    return SerialDaq(port, config.daq, name=name)


def open_supply(config: RigConfig, *, name: str = "supply",
                sleep: Callable[[float], None] | None = None) -> ScpiSupply:
    """Open the supply's serial port and return its driver."""
    port = open_serial(config.supply.port, config.supply.timeout_s, name)
    if sleep is None:
        return ScpiSupply(port, config.supply, config.limits, name=name)
    return ScpiSupply(port, config.supply, config.limits, name=name, sleep=sleep)


@dataclass
class RigDevices:
    """The three drivers of a rig; :meth:`safe_state` and :meth:`close` act on all of them."""

    actuator: ModbusActuator
    daq: SerialDaq
    supply: ScpiSupply

    def safe_state(self) -> None:
        """Actuator stopped, coil off, DAQ stopped.

        Every device is tried; the first failure is raised afterwards.
        """
        errors: list[DeviceError] = []
        for dev in (self.actuator, self.supply, self.daq):
            try:
                dev.safe_state()
            except DeviceError as err:
                errors.append(err)
        if errors:
            raise errors[0]

    def close(self) -> None:
        """Close every transport."""
        for dev in (self.daq, self.supply, self.actuator):
            dev.close()

    def __enter__(self) -> RigDevices:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_rig(config: RigConfig) -> RigDevices:
    """Open all three links; if one fails, the ones already open are closed again."""
    actuator = open_actuator(config)
    try:
        daq = open_daq(config)
    except BaseException:
        actuator.close()
        raise
    try:
        supply = open_supply(config)
    except BaseException:
        daq.close()
        actuator.close()
        raise
    return RigDevices(actuator, daq, supply)


def _conforms(a: ModbusActuator, d: SerialDaq, s: ScpiSupply) -> tuple[Actuator, Daq, CoilSupply]:
    """Never called: lets mypy check that the drivers implement the Protocols."""
    return a, d, s
