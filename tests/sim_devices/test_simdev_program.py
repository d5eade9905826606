"""A displacement program over a real transport: the driver uploads it to the simulated drive
(a real pymodbus server on 127.0.0.1, or RTU on a pty), the drive plays it through its servo
lag, and the DAQ (on a pty) measures it.

The program is started while the DAQ is stopped, so in ``max`` mode it starts at a known
virtual time and the samples do not depend on the machine's speed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient

from rig import wiring
from rig.core.config import default_rig_config
from sequences.programs import Chirp, render
from sim.config import SimConfig
from sim.devices.rig import start_simulated_rig
from sim.plant import SimplePlant, SimplePlantParams

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize("link", ["tcp", "rtu"])
def test_the_drive_plays_an_uploaded_table_with_its_servo_lag(link: str) -> None:
    sim = SimConfig.model_validate({"devices": {"speed": "max", "actuator": {"link": link}}})
    plant = SimplePlant(SimplePlantParams(servo_tau_s=0.004))
    with start_simulated_rig(sim, plant=plant) as rig:
        assert rig.config.actuator.program is not None
        rate = rig.config.actuator.program.rate_hz
        t, x = render(Chirp(amplitude_mm=5.0, f0_hz=0.5, f1_hz=4.0, duration_s=2.0), rate)
        act = wiring.open_actuator(rig.config)
        daq = wiring.open_daq(rig.config)
        try:
            act.initialize()
            act.enable()
            sent = act.load_program(x, between=act.heartbeat)
            n_blocks = math.ceil(len(x) / 123)
            assert sent == 3 + n_blocks
            fc16 = [r for r in rig.actuator.requests if r.function_code == 16]
            beats = [r for r in rig.actuator.requests if r.function_code == 6 and r.address == 6]
            assert len(beats) == 1 + n_blocks   # initialize, then one after every block
            assert [r.address for r in fc16] == [1000 + 123 * k for k in range(n_blocks)]
            assert [r.count for r in fc16][:-1] == [123] * (n_blocks - 1)
            table = rig.actuator.model.table[:len(x)]
            want = [round(v / 1e-5) & 0xFFFF for v in x]
            assert table == want
            daq.initialize()
            act.start()  # while the DAQ is stopped: the program starts at a known time
            assert act.status().running
            daq.start()
            blocks = []
            got = 0
            while got < int(2.4 * daq.sample_rate_hz):
                b = daq.read_block(max_frames=2000, timeout_s=5.0)
                blocks.append(b)
                got += len(b)
                act.heartbeat()
            daq.stop()
            st = act.status()
            assert not st.running and not st.fault   # the table has been played to its end
            act.stop()
            act.safe_state()
        finally:
            act.close()
            daq.close()
    ts = np.concatenate([b.t for b in blocks])
    xs = np.concatenate([b.x_m for b in blocks])
    # the measured stroke follows the table, late by about the servo lag (first order, 4 ms)
    delays = np.arange(0.0, 0.0101, 0.0005)
    rms = [float(np.sqrt(np.mean((xs - np.interp(ts - d, t, x)) ** 2))) for d in delays]
    best = float(delays[int(np.argmin(rms))])
    assert 0.003 <= best <= 0.005
    assert min(rms) < 0.01 * 0.005                       # within 1 % of the amplitude
    assert rms[0] > 3 * min(rms)                         # and the lag is really there
    assert abs(xs[-1]) < 1e-5                            # back at mid-stroke


def test_the_drive_refuses_a_table_length_beyond_its_buffer_and_a_start_without_a_table() -> None:
    with start_simulated_rig(SimConfig(), plant=SimplePlant(), speed="max") as rig:
        c = ModbusTcpClient(rig.actuator.host, port=rig.actuator.port, timeout=2.0)
        assert c.connect()
        try:
            assert not c.write_register(0, 1, device_id=1).isError()        # enable
            assert not c.write_register(1, 2, device_id=1).isError()        # table mode
            rr = c.write_register(4, 1, device_id=1)                        # run, no table
            assert rr.isError() and rr.exception_code == 3
            rr = c.write_register(20, 20001, device_id=1)                   # > 20000 points
            assert rr.isError() and rr.exception_code == 3
            rr = c.write_registers(20990, [0] * 20, device_id=1)            # past the table
            assert rr.isError() and rr.exception_code == 2
            assert not rig.actuator.model.running
        finally:
            c.close()


def test_a_default_rig_config_declares_a_table() -> None:
    prog = default_rig_config().actuator.program
    assert prog is not None and prog.kind == "table" and prog.table is not None
    assert (prog.table.address, prog.table.capacity, prog.rate_hz) == (1000, 20000, 1000.0)
