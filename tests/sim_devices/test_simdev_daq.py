"""The DAQ driver against the DAQ emulator over a real pseudo-terminal, faults included."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from drivers.daq import SerialDaq
from rig.core.errors import DeviceTimeout, LinkError
from rig.core.records import SampleBlock
from rig.wiring import RigDevices, open_daq
from sim.devices.rig import SimulatedRig

pytestmark = pytest.mark.timeout(60)

# one count of each channel (the calibration gains of rig/default_rig.toml), halved
HALF_COUNT = {"x_m": 0.5e-8, "F_N": 0.5e-3, "I_A": 0.5e-6, "T_C": 0.5e-4}


def read_frames(daq: SerialDaq, n: int, **kw: Any) -> list[SampleBlock]:
    blocks, got = [], 0
    while got < n:
        b = daq.read_block(max_frames=n - got, **kw)
        blocks.append(b)
        got += len(b)
    return blocks


def cat(blocks: list[SampleBlock], name: str) -> np.ndarray:
    return np.concatenate([getattr(b, name) for b in blocks])


def moving(devices: RigDevices, amp: float = 0.02, freq: float = 2.0, current: float = 0.8
           ) -> None:
    devices.actuator.initialize()
    devices.supply.initialize()
    devices.supply.set_output(True)
    devices.supply.set_current(current)
    devices.actuator.enable()
    devices.actuator.set_sine(amp, freq)
    devices.actuator.start()


@pytest.mark.parametrize("rate", [5000, 20000])
def test_samples_are_the_plant_in_si_units_with_nothing_lost(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices], rate: int
) -> None:
    sim = make_rig(record_truth=True)
    dev = open_devices(sim.config)
    moving(dev)
    dev.daq.initialize()
    dev.daq.configure(rate)
    dev.daq.start()
    blocks = read_frames(dev.daq, rate)  # one second of samples
    n_sent = dev.daq.stop()
    assert sum(b.lost_frames for b in blocks) == 0
    assert sum(b.crc_errors for b in blocks) == 0
    t = cat(blocks, "t")
    assert np.array_equal(np.rint(t * rate).astype(int), np.arange(rate))
    _, truth = sim.daq.truth.arrays()
    assert n_sent == sim.daq.next_seq and n_sent >= rate
    for i, sig in enumerate(("x_m", "F_N", "I_A", "T_C")):
        err = np.abs(cat(blocks, sig) - truth[:rate, i])
        assert err.max() <= HALF_COUNT[sig] * 1.000001, sig
    x = cat(blocks, "x_m")
    assert np.abs(x[-rate // 2:]).max() == pytest.approx(0.02, rel=2e-3)   # past the ramp
    F = cat(blocks, "F_N")
    assert 500.0 < np.abs(F).max() < 6000.0
    assert cat(blocks, "I_A")[-1] == pytest.approx(0.8, abs=1e-4)


def test_zero_tares_the_channel_at_its_present_reading(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig()
    dev = open_devices(sim.config)
    dev.daq.initialize()
    dev.daq.start()
    before = read_frames(dev.daq, 50)
    dev.daq.stop()
    dev.daq.zero("T_C")
    dev.daq.start()
    after = read_frames(dev.daq, 50)
    dev.daq.stop()
    assert cat(before, "T_C") == pytest.approx(25.0, abs=1e-4)
    assert cat(after, "T_C") == pytest.approx(0.0, abs=1e-4)
    assert sim.daq.commands == ["*IDN?", "CHAN?", "RATES?", "RATE 5000", "RATE?", "START", "STOP",
                                "ZERO 3", "START", "STOP"]


@pytest.mark.parametrize(
    ("faults", "lost", "crc"),
    [
        ({"corrupt_frames": [100, 250, 251]}, 3, 3),
        ({"drop_byte_frames": [400, 1999]}, 2, 2),
        ({"drop_frames": [50, 51, 52, 3000]}, 4, 0),
        ({"corrupt_frames": [10], "drop_byte_frames": [20], "drop_frames": [30]}, 3, 2),
    ],
)
def test_damaged_frames_are_counted_exactly_and_the_rest_is_intact(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices],
    faults: dict[str, list[int]], lost: int, crc: int,
) -> None:
    sim = make_rig({"daq": {"faults": faults}}, record_truth=True)
    dev = open_devices(sim.config)
    moving(dev)
    dev.daq.start()
    blocks = read_frames(dev.daq, 5000 - lost)
    assert sum(b.lost_frames for b in blocks) == lost
    assert sum(b.crc_errors for b in blocks) == crc
    seq = np.rint(cat(blocks, "t") * 5000).astype(int)
    damaged = sorted({s for v in faults.values() for s in v})
    assert np.array_equal(seq, np.setdiff1d(np.arange(5000), damaged))
    _, truth = sim.daq.truth.arrays()
    assert np.abs(cat(blocks, "F_N") - truth[seq, 1]).max() <= HALF_COUNT["F_N"] * 1.000001
    dev.daq.safe_state()
    assert not sim.daq.streaming


def test_random_corruption_is_reproducible_for_a_seed(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    counts = []
    for _ in range(2):
        sim = make_rig({"daq": {"faults": {"corrupt_prob": 0.01, "drop_byte_prob": 0.005}}},
                       seed=42)
        daq = open_daq(sim.config)
        try:
            daq.start()
            blocks = read_frames(daq, 4000)
            last = round(blocks[-1].t[-1] * 5000)
            counts.append((sum(b.lost_frames for b in blocks), sum(b.crc_errors for b in blocks),
                           last))
            daq.safe_state()
        finally:
            daq.close()
    assert counts[0] == counts[1]
    lost, crc, last = counts[0]
    assert 40 <= lost <= 90 and crc == lost and last + 1 - 4000 == lost


def test_a_stall_longer_than_the_timeout_is_a_timeout_then_the_stream_resumes_intact(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"daq": {"faults": {"stall_at_frame": 1000, "stall_s": 0.5}}})
    dev = open_devices(sim.config)
    dev.daq.start()
    blocks = read_frames(dev.daq, 1000)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"no (frames|complete frame)"):
        dev.daq.read_block(timeout_s=0.2)
    assert 0.15 < time.monotonic() - t0 < 0.8
    blocks += read_frames(dev.daq, 1000, timeout_s=1.0)
    assert sum(b.lost_frames for b in blocks) == 0
    assert np.array_equal(np.rint(cat(blocks, "t") * 5000).astype(int), np.arange(2000))
    dev.daq.safe_state()
    assert not sim.daq.streaming


def test_a_link_that_drops_and_comes_back_is_reopened_and_the_gap_reported(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"daq": {"faults": {"disconnect_at_frame": 3000, "disconnect_s": 0.4}}})
    dev = open_devices(sim.config)
    dev.daq.start()
    blocks = read_frames(dev.daq, 2000)
    errors = []
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            b = dev.daq.read_block(timeout_s=0.2)
        except LinkError as err:
            errors.append(str(err))
            time.sleep(0.05)
            continue
        blocks.append(b)
        if errors:
            break
    assert errors and errors[0].startswith(("daq: link lost while reading frames",
                                            "daq: link down and cannot be reopened"))
    assert any("cannot be reopened" in e for e in errors)  # refused while unplugged
    assert sim.daq.port.generation == 2
    after = blocks[-1]
    seq = np.rint(cat(blocks, "t") * 5000).astype(int)
    assert np.all(np.diff(seq) >= 1)
    gap = after.seq0 - seq[-len(after) - 1] - 1
    assert gap > 0 and after.lost_frames == gap   # what the unplug swallowed, reported once
    assert sum(b.lost_frames for b in blocks) == seq[-1] + 1 - len(seq)
    dev.daq.safe_state()
    assert not sim.daq.streaming
