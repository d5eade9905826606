"""The DAQ's status byte through the engine: overruns and the onset of ADC saturation become
``daq_status`` events in the campaign log (emulators, real drivers, real log)."""

from __future__ import annotations

from pathlib import Path

import pytest
from engine_helpers import campaign, rig_config, run_on_sim

from rig.log import open_log
from sim.config import SimConfig

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]  # on the device emulators


def test_overruns_and_saturation_are_logged_events(tmp_path: Path) -> None:
    base = rig_config()
    chans = [c.model_copy(update={"gain": 1e-6}) if c.signal == "T_C" else c
             for c in base.daq.channels]   # 25 °C = 25e6 counts: the thermocouple ADC clips
    config = base.model_copy(update={"daq": base.daq.model_copy(
        update={"status_byte": True, "channels": chans})})
    sim = SimConfig.model_validate({"seed": 3, "devices": {"daq": {"faults": {
        "overrun_frames": [200, 201]}}}})
    camp = campaign(currents_A=[0.0], frequencies_Hz=[2.0], settle_cycles=1, record_cycles=1)
    run = run_on_sim(tmp_path, camp, sim=sim, config=config)
    assert run.error is None, run.error
    s = run.summary
    assert s is not None and s.outcome == "completed", (s.outcome, s.reason)
    events = run.recorder.events("daq_status")
    overruns = sum(e.data["overruns"] for e in events)
    # frames 200 and 201 of every run of the DAQ (START restarts the count) carry the flag
    starts = run.state.daq_commands.count("START")
    assert overruns == 2 * starts, [e.message for e in events]
    # a saturation that lasts the whole campaign is one event (its onset), not one per block
    onsets = [e for e in events if e.data["overruns"] == 0]
    assert len(onsets) == 1 and onsets[0].data["saturated_frames"] > 0
    assert onsets[0].data["seq0"] == 0
    blocks = run.recorder.kinds("block")
    assert sum(b.saturated_frames for b in blocks) == sum(len(b) for b in blocks)
    with open_log(run.log_path) as r:
        (t,) = r.tests()
        logged = [e for e in t.events() if e.kind == "daq_status"]
        assert logged and logged[0].message.startswith("DAQ reports ")
