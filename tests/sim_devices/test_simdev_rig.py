"""The simulated rig as a whole: lifecycle, clock modes, determinism, any plant, rig sim serve."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from rig.core.config import RigConfig, SerialPortConfig, load_rig_config
from rig.core.errors import DeviceTimeout, LinkError
from rig.wiring import RigDevices, open_daq, open_rig, open_supply
from sim.devices.rig import SimulatedRig
from sim.devices.world import SimWorld, VirtualClock
from sim.plant import PlantState, SensorBlock, SimplePlant

pytestmark = pytest.mark.timeout(60)

ROOT = Path(__file__).resolve().parents[2]


def test_start_exposes_links_to_every_emulator_and_close_removes_everything(
    make_rig: Callable[..., SimulatedRig],
) -> None:
    sim = make_rig()
    cfg = sim.config
    assert cfg.actuator.link.kind == "tcp" and cfg.actuator.link.host == "127.0.0.1"
    assert Path(cfg.daq.port.url).is_symlink() and Path(cfg.supply.port.url).is_symlink()
    assert os.readlink(cfg.daq.port.url) == sim.daq.port.tty_name
    lines = sim.describe()
    assert lines[0].startswith("actuator  Modbus TCP 127.0.0.1:")
    assert f"{cfg.daq.port.url} -> /dev/pts/" in lines[1]
    names = {t.name for t in threading.enumerate()}
    assert {"sim-actuator", "sim-daq", "sim-supply"} <= names
    sim.close()
    assert not sim.directory.exists()
    assert not {"sim-actuator", "sim-daq", "sim-supply"} & {t.name for t in threading.enumerate()}
    sim.close()  # idempotent


def _run_once(make_rig: Callable[..., SimulatedRig], seed: int) -> tuple[np.ndarray, ...]:
    sim = make_rig({"daq": {"faults": {"corrupt_prob": 0.005}}}, seed=seed)
    dev = open_rig(sim.config)
    try:
        dev.supply.initialize()
        dev.supply.set_output(True)
        dev.supply.set_current(0.6)
        dev.actuator.initialize()
        dev.actuator.enable()
        dev.actuator.set_sine(0.012, 3.0)
        dev.actuator.start()
        dev.daq.initialize()
        dev.daq.start()
        blocks = []
        while sum(len(b) for b in blocks) < 3000:
            blocks.append(dev.daq.read_block(max_frames=3000 - sum(len(b) for b in blocks)))
        dev.safe_state()
    finally:
        dev.close()
    return (np.concatenate([b.t for b in blocks]), np.concatenate([b.x_m for b in blocks]),
            np.concatenate([b.F_N for b in blocks]),
            np.array([sum(b.lost_frames for b in blocks), sum(b.crc_errors for b in blocks)]))


def test_as_fast_as_read_the_samples_are_identical_for_a_seed(
    make_rig: Callable[..., SimulatedRig],
) -> None:
    a = _run_once(make_rig, seed=7)
    b = _run_once(make_rig, seed=7)
    c = _run_once(make_rig, seed=8)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert a[3][0] > 0                       # the seeded corruption did happen...
    assert not np.array_equal(a[0], c[0])     # ...and another seed corrupts other frames


@pytest.mark.parametrize("speed", ["realtime", 3.0])
def test_a_paced_clock_streams_at_the_sample_rate_times_the_speed(
    make_rig: Callable[..., SimulatedRig], speed: str | float
) -> None:
    sim = make_rig(speed=speed)
    daq = open_daq(sim.config)
    try:
        daq.start()
        daq.read_block()
        t0 = time.monotonic()
        frames = 0
        while time.monotonic() - t0 < 0.4:
            frames += len(daq.read_block())
        wall = time.monotonic() - t0
        daq.stop()
    finally:
        daq.close()
    factor = 1.0 if speed == "realtime" else float(speed)
    # paced: never ahead of the clock; behind it only as far as a busy reader lags (a loaded
    # 2-core machine reads 15 000 frames/s with less to spare than an idle one)
    rate = frames / wall
    assert rate <= 1.2 * 5000 * factor
    assert rate >= 0.4 * 5000 * factor


def test_the_virtual_clock_modes() -> None:
    now = [100.0]
    clock = VirtualClock("realtime", monotonic=lambda: now[0])
    now[0] += 2.5
    assert clock.now() == pytest.approx(2.5) and clock.paced
    assert clock.wall_until(3.0) == pytest.approx(0.5)
    fast = VirtualClock(4.0, monotonic=lambda: now[0])
    now[0] += 1.0
    assert fast.now() == pytest.approx(4.0) and fast.wall_until(6.0) == pytest.approx(0.5)
    free = VirtualClock("max")
    free.advance_to(1.25)
    free.advance_to(1.0)
    assert free.now() == 1.25 and not free.paced and free.wall_until(9.0) == 0.0
    with pytest.raises(ValueError, match="speed"):
        VirtualClock(0.0)
    world = SimWorld(SimplePlant(), VirtualClock("realtime", monotonic=lambda: now[0]))
    now[0] += 0.25
    assert world.state().t == pytest.approx(0.25)   # paced: the plant catches up on a 1 ms grid


class RampPlant:
    """A plant with a known answer: x = 1 mm/s * t, F = 100 N * current, T = 30 degC."""

    def __init__(self) -> None:
        self._t = 0.0
        self._i = 0.0

    @property
    def t(self) -> float:
        return self._t

    def set_drive(self, amplitude_m: float, frequency_hz: float, running: bool) -> None:
        pass

    def set_current(self, current_a: float) -> None:
        self._i = current_a

    def run(self, t: np.ndarray) -> SensorBlock:
        assert t[0] > self._t
        self._t = float(t[-1])
        n = len(t)
        return SensorBlock(t, 1e-3 * t, np.full(n, 100.0 * self._i), np.full(n, self._i),
                           np.full(n, 30.0))

    def state(self) -> PlantState:
        return PlantState(self._t, 1e-3 * self._t, 1e-3, 100.0 * self._i, self._i, 30.0, False)


def test_any_plant_drives_the_emulators(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig(plant=RampPlant())
    dev = open_devices(sim.config)
    dev.supply.initialize()
    dev.supply.set_output(True)
    dev.supply.set_current(1.25)
    dev.daq.start()
    b = dev.daq.read_block(max_frames=100)
    dev.daq.stop()
    t_virtual = (np.rint(b.t * 5000) + 1) / 5000   # sample k is at t0 + (k+1)/rate, t0 = 0
    assert b.x_m == pytest.approx(1e-3 * t_virtual, abs=0.6e-8)
    assert b.F_N == pytest.approx(np.full(len(b), 125.0), abs=0.6e-3)
    assert b.T_C == pytest.approx(np.full(len(b), 30.0), abs=0.6e-4)


def test_wiring_names_the_device_and_port_it_cannot_open(fast_config: RigConfig,
                                                         tmp_path: Path) -> None:
    missing = str(tmp_path / "nothing-here")
    cfg = fast_config.model_copy(update={
        "daq": fast_config.daq.model_copy(update={"port": SerialPortConfig(url=missing)}),
        "supply": fast_config.supply.model_copy(update={"port": SerialPortConfig(url=missing)}),
    })
    with pytest.raises(LinkError, match=f"daq: cannot open serial port {missing}"):
        open_daq(cfg)
    with pytest.raises(LinkError, match=f"supply: cannot open serial port {missing}"):
        open_supply(cfg)


def test_rig_sim_serve_prints_the_links_serves_them_and_cleans_up_on_ctrl_c(
    tmp_path: Path,
) -> None:
    sim_toml = tmp_path / "sim.toml"
    sim_toml.write_text('seed = 3\n[devices]\nspeed = "max"\n', encoding="utf-8")
    written = tmp_path / "rig.toml"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig", "sim", "serve", "--config", str(sim_toml), "--plant",
         "simple", "--speed", "max", "--write-rig-config", str(written)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        assert proc.stdout is not None
        lines = []
        while not lines or not lines[-1].startswith(("Ctrl-C", "Traceback")):
            line = proc.stdout.readline()
            assert line, proc.stderr.read() if proc.stderr else ""
            lines.append(line.strip())
        assert lines[0].startswith("rig sim serve: simulated devices running")
        assert lines[1].startswith("actuator  Modbus TCP 127.0.0.1:")
        assert lines[4] == f"rig config: {written}"
        cfg = load_rig_config(written)
        with open_rig(cfg) as dev:
            assert dev.daq.initialize() == "RIGSIM,DAQ-4,SN0001,1.0"
            assert dev.supply.initialize() == "RIGSIM,PSU-1,SN0002,1.0"
            assert not dev.actuator.initialize().fault
        directory = Path(cfg.daq.port.url).parent
        assert directory.exists()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "rig sim serve: interrupted" in out and "stopped; devices closed" in out
    assert not directory.exists()


def test_rig_sim_serve_reports_a_bad_config_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "sim.toml"
    bad.write_text("[devices]\nspeed = \"warp\"\n", encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "rig", "sim", "serve", "--config", str(bad)],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.startswith(f"rig: error: {bad}: ")
    assert "devices.speed" in r.stderr and "'max', 'realtime' or a positive factor" in r.stderr
    assert r.stderr.count("\n") == 1
    assert "Traceback" not in r.stderr


def test_rig_safe_state_makes_every_device_safe_even_if_one_fails(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"actuator": {"faults": {"silent_after_requests": 7, "silent_s": 2.0}}})
    dev = open_devices(sim.config)
    dev.actuator.initialize()
    dev.actuator.enable()
    dev.actuator.set_sine(0.01, 1.0)             # requests 5-7; then the drive goes silent
    dev.supply.initialize()
    dev.supply.set_output(True)
    dev.supply.set_current(1.0)
    dev.daq.start()
    dev.daq.read_block()
    with pytest.raises(DeviceTimeout, match="actuator: safe state not confirmed"):
        dev.safe_state()
    assert (sim.supply.setpoint, sim.supply.output) == (0.0, False)   # still made safe
    assert not sim.daq.streaming
