"""A whole small campaign on the simulated rig through the real drivers, the log checked."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from engine_helpers import campaign, run_on_sim

from rig.log import open_log
from sequences.campaign import CurrentStep
from sequences.sequencer import PlanOptions

pytestmark = [pytest.mark.timeout(120), pytest.mark.slow]  # on the device emulators


@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("campaign")
    camp = campaign(cooling_pause_s=1.0)
    return camp, run_on_sim(tmp, camp)


def test_every_test_complete_once_with_its_cycles_and_fits(full_run) -> None:
    camp, run = full_run
    assert run.error is None
    s = run.summary
    assert s.outcome == "completed", s.reason
    ids = [t.test_id for t in camp.tests()]
    assert s.completed == ids
    assert s.cycles == 4 * 3 and s.fits == 4 * 3 and s.fit_failures == 0
    assert s.lost_frames == 0 and s.crc_errors == 0
    with open_log(run.log_path) as r:
        assert list(r.completed_ids()) == ids
        assert r.attempts() == []
        for tv, spec in zip(r.tests(), camp.tests(), strict=True):
            assert tv.complete and tv.attempt == 1
            assert tv.setpoint.current_a == spec.current_a
            assert tv.setpoint.frequency_hz == spec.frequency_hz
            cycles = tv.cycles()
            assert [c.index for c in cycles] == [0, 1, 2]
            raw = tv.raw()
            n_period = 5000 / spec.frequency_hz
            for c in cycles:
                # a whole cycle at 5 kHz: one period of samples, from an upward crossing
                assert abs((c.end - c.start) - n_period) <= 3
                x = raw.x_m[c.start:c.end]
                assert x[0] >= -2e-4 and x[-1] < 2e-4
                assert 0.5 * (x.max() - x.min()) == pytest.approx(spec.amplitude_m, rel=0.03)
            fits = tv.fits()
            assert [f.cycle_index for f in fits] == [0, 1, 2]
            assert all(f.latency_s > 0 for f in fits)
            assert set(fits[0].models) == {"bingham", "biviscous", "hysteretic_biviscous",
                                           "nvep"}
            # the raw data is all there, ramp to ramp-out: at least settle + record cycles
            assert tv.n_samples > (spec.settle_cycles + spec.record_cycles) * n_period
            assert [e.kind for e in tv.events()] == ["steady"]


def test_fitted_parameters_match_the_simulated_damper(full_run) -> None:
    _, run = full_run
    plant = run.plant
    with open_log(run.log_path) as r:
        for tv in r.tests():
            sp = tv.setpoint
            true = plant.damper_params(sp.current_a, sp.frequency_hz)
            for f in tv.fits():
                nv = f.models["nvep"]
                assert nv["converged"]
                assert nv["force_error"] < 0.01  # NVEP is the plant's own model
                p = nv["params"]
                assert p["Fc"] == pytest.approx(true["Fc"], rel=0.05, abs=8.0)
                assert p["Cvi"] == pytest.approx(true["Cvi"], rel=0.06)
                # equivalent damping: the measured loop's energy over pi w X^2, sane for an MR
                # damper of this size (1-2 kN s/m at 0 A, about 6-9 kN s/m at 1 A)
                lo, hi = (800, 2000) if sp.current_a == 0 else (5000, 10000)
                assert lo < f.Ceq_Ns_m < hi


def test_records_flow_in_order_and_the_rig_ends_safe(full_run) -> None:
    camp, run = full_run
    rec = run.recorder
    assert rec.closed == 1
    order = [k for k, _ in rec.items if k != "block"]
    # per test: start, steady event, then cycles and fits (a fit after its cycle), end
    for spec in camp.tests():
        i0 = rec.items.index(("start", spec))
        i1 = rec.items.index(("end", (spec.test_id, True)))
        inside = [(k, r) for k, r in rec.items[i0:i1] if k in ("cycle", "fit")]
        cycles = [r.index for k, r in inside if k == "cycle"]
        fits = [r.cycle_index for k, r in inside if k == "fit"]
        assert cycles == [0, 1, 2] and sorted(fits) == [0, 1, 2]
        for k, r in inside:
            if k == "fit":
                assert ("cycle", r.cycle_index) in [(kk, rr.index) for kk, rr in inside
                                                    if kk == "cycle"][: r.cycle_index + 1]
    assert order.count("start") == 4 and order.count("end") == 4
    assert [e.kind for e in rec.events("pause")] == ["pause"] * 3
    assert run.state.safe, run.state
    assert run.state.drive_fault_code == 0
    assert run.state.errors == []


def test_supply_ramps_at_its_slew_rate(full_run) -> None:
    _, run = full_run
    # 0 -> 1 A at 10 A/s in 10 ms steps: ten setpoints 0.1 .. 1.0 A, and back the same way
    cmds = [c for c in run.state.supply_commands if c.startswith("CURR ")]
    values = [float(c.split()[1]) for c in cmds]
    up = values.index(1.0)
    assert values[up - 9:up + 1] == pytest.approx([0.1 * k for k in range(1, 11)])
    assert max(abs(b - a) for a, b in itertools.pairwise(values)) <= 0.1 + 1e-9


def test_a_current_step_test_records_the_step(tmp_path: Path) -> None:
    camp = campaign(currents_A=[0.0], frequencies_Hz=[2.0], record_cycles=1,
                    current_steps=[CurrentStep(from_A=0.0, to_A=1.0, frequency_Hz=2.0,
                                               duration_s=2.0)])
    run = run_on_sim(tmp_path, camp)
    assert run.error is None and run.summary.outcome == "completed", run.summary.reason
    with open_log(run.log_path) as r:
        tv = r.test("step_I0.00A-1.00A_f2.00Hz")
        assert tv.complete
        raw = tv.raw()
        cycles = tv.cycles()
        # 2 s at 2 Hz: three or four whole cycles inside the window after the step
        assert 3 <= len(cycles) <= 4
        first, last = cycles[0], cycles[-1]
        i_first = np.mean(raw.I_A[first.start:first.end])
        i_last = np.mean(raw.I_A[last.start:last.end])
        assert i_first < 0.9 and i_last == pytest.approx(1.0, abs=0.03)
        # the first cycle holds the step (the current rises through it), the last is at 1 A
        ceq = [f.Ceq_Ns_m for f in tv.fits()]
        assert len(ceq) == len(cycles)
        assert ceq[0] < 0.8 * ceq[-1]
        assert 7000 < ceq[-1] < 10000


def test_settle_timeout_records_anyway_with_an_event(tmp_path: Path) -> None:
    camp = campaign(currents_A=[0.5], frequencies_Hz=[3.0], settle_cycles=1, record_cycles=2)
    run = run_on_sim(tmp_path, camp, plan_options=PlanOptions(settle_tolerance=1e-9,
                                                              settle_timeout_cycles=3))
    assert run.summary.outcome == "completed"
    (ev,) = run.recorder.events("settle_timeout")
    assert ev.data["cycles"] == 4 and "recording anyway" in ev.message
    assert run.recorder.events("steady") == []
    assert run.summary.cycles == 2
