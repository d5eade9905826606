"""The operator's dashboard (``LiveView(loops=True)``): a recorded campaign replayed into it,
screen snapshots of a 100 x 30 terminal (rich Console capture), loops, Ceq map, trip banner.

The campaign (tests/data/live_replay.npz, made by tests/data/make_live_replay.py from a
``rig run`` on the simulated rig) has six tests; a drive fault (overload) stops the sixth after
its first cycle. Cycles are replayed with their kinematics derived as the engine derives them
(``fourier_kinematics``), fits and events as logged. Set ``RIG_UPDATE_SNAPSHOTS=1`` to rewrite
the snapshot files after a deliberate change of the layout.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from rig.analysis.signal import fourier_kinematics
from rig.core.records import CycleRecord, EventRecord, FitRecord
from rig.live import LiveView
from rig.live_plots import loop_plot, scatter_plot
from rig.log import TestSetpoint

DATA = Path(__file__).parent / "data"


class Clock:
    def __init__(self) -> None:
        self.t = 500.0

    def __call__(self) -> float:
        return self.t


def replay(view: LiveView, clock: Clock, stop_after_test: int | None = None) -> Iterator[str]:
    """Feed the recorded campaign; yields each test id after its end."""
    npz = np.load(DATA / "live_replay.npz")
    tests = json.loads(bytes(npz["meta"]).decode("utf-8"))
    for k, t in enumerate(tests):
        tid = t["test_id"]
        view.on_test_start(TestSetpoint(tid, t["current_a"], t["frequency_hz"],
                                        t["amplitude_m"]))
        clock.t += 2.0
        events = list(t["events"])
        while events and events[0]["kind"] == "steady":
            e = events.pop(0)
            view.on_event(EventRecord(clock.t, e["kind"], e["message"], tid, e["data"]))
        fits = {f["cycle_index"]: f for f in t["fits"]}
        for c in t["cycles"]:
            i = c["index"]
            ts, x, F = (npz[f"{k}_{i}_{n}"] for n in ("t", "x", "F"))
            kin = fourier_kinematics(ts, x, c["frequency_hz"])
            view.on_cycle(CycleRecord(tid, i, ts, x, kin.v, kin.a, F, c["frequency_hz"],
                                      c["current_a"]))
            clock.t += 1.0 / c["frequency_hz"]
            f = fits[i]
            view.on_fit(FitRecord(tid, i, f["energy_J"], f["Ceq_Ns_m"], f["Kstorage_N_m"],
                                  f["Kloss_N_m"], f["models"], latency_s=f["latency_s"]))
        for e in events:
            view.on_event(EventRecord(clock.t, e["kind"], e["message"], tid, e["data"]))
        clock.t += 0.5
        view.on_test_end(tid, t["completed"])
        yield tid
        if stop_after_test is not None and k + 1 >= stop_after_test:
            return


def screen(view: LiveView) -> str:
    console = Console(file=io.StringIO(), width=100, height=30, color_system=None, record=True)
    console.print(view.render())
    return console.export_text()


def check_snapshot(name: str, text: str) -> None:
    path = DATA / name
    if os.environ.get("RIG_UPDATE_SNAPSHOTS") == "1":
        path.write_text(text, encoding="utf-8")
    assert text == path.read_text(encoding="utf-8")


def _view(clock: Clock) -> LiveView:
    return LiveView(6, console=Console(file=io.StringIO(), width=100), clock=clock, live=False,
                    loops=True, title="rig campaign 'replay'")


def test_mid_campaign_screen_shows_loops_with_the_fit_and_the_growing_ceq_map() -> None:
    clock = Clock()
    view = _view(clock)
    done = list(replay(view, clock, stop_after_test=3))
    assert done == ["I0.00A_f1.00Hz", "I0.00A_f2.00Hz", "I0.25A_f1.00Hz"]
    text = screen(view)
    lines = text.splitlines()
    assert len(lines) <= 30 and max(len(ln) for ln in lines) == 100
    check_snapshot("live_mid.txt", text)
    assert "3/6 tests 50%" in text and "interlocks OK" in text
    assert "F [kN] vs x  #1 +nvep" in text and "F [kN] vs v  #1 +nvep" in text
    assert "12.7 mm" in text and "mm/s" in text
    assert "Ceq [kN.s/m] vs I  1=1 2=2 Hz" in text
    assert "TRIP" not in text and "FAULT" not in text
    # the map holds one point per test: mean Ceq of its fits, at the test's current
    st = view.status
    assert sorted((v[0], v[1]) for v in st.ceq.values()) == [(0.0, 1.0), (0.0, 2.0),
                                                              (0.25, 1.0)]
    # the NVEP curve drawn is the fit's model along the cycle: its error matches the logged one
    cyc = st.last_cycle
    assert cyc is not None and st.loop_fit_N is not None
    fit = st.last_fit
    assert fit is not None
    rms = np.sqrt(np.mean((np.asarray(cyc.F_N) - st.loop_fit_N) ** 2))
    logged = fit.models["nvep"]["force_error"]
    assert rms / np.abs(cyc.F_N).max() == pytest.approx(logged, rel=0.25)


def test_end_screen_shows_the_fault_banner_device_and_safe_state() -> None:
    clock = Clock()
    view = _view(clock)
    assert len(list(replay(view, clock))) == 6
    text = screen(view)
    lines = text.splitlines()
    assert len(lines) <= 30 and max(len(ln) for ln in lines) == 100
    check_snapshot("live_end.txt", text)
    assert "5/6 tests 83%" in text
    assert " FAULT (I0.50A_f2.00Hz): actuator fault: drive fault 2: overload" in text
    assert (" device: actuator   rig: safe: actuator stopped and disabled, coil at 0 A and off, "
            "DAQ stopped") in text
    assert "interlocks FAULT" in text
    assert len(view.status.ceq) == 6   # the faulted test's one fitted cycle counts too


def test_the_banner_says_a_trip_before_the_safe_state_is_confirmed_and_names_the_sensor() -> None:
    clock = Clock()
    view = _view(clock)
    view.on_test_start(TestSetpoint("I1_f2", 1.0, 2.0, 0.0254))
    view.on_event(EventRecord(0.0, "trip", "force: |F| = 6100 N exceeds limits.max_force_N = "
                              "6000", "I1_f2", {"limit": "force"}))
    text = screen(view)
    assert " TRIP (I1_f2): force: |F| = 6100 N exceeds limits.max_force_N = 6000" in text
    assert " device: daq (load cell)   rig: motion stopping: safe state pending" in text
    view.on_event(EventRecord(0.0, "safe_state", "safe state NOT confirmed: supply: no reply",
                              "I1_f2", {"confirmed": False}))
    assert "rig: NOT SAFE: safe state NOT confirmed: supply: no reply" in screen(view)


def test_plots_have_fixed_size_and_exact_dots() -> None:
    x = np.array([-1.0, 1.0])
    y = np.array([-1.0, 1.0])
    p = loop_plot("diag", [(x, y, "")], width=12, height=2, unit_x="mm").plain.splitlines()
    assert p == ["diag        ",
                 " 1.00 │⠀⠀⢀⠤⠊",   # 10 x 8 dots: a line from bottom left to top right
                 "-1.00 │⡠⠒⠁⠀⠀",
                 "      └-1.00"]   # no room for the right-hand label at this width
    s = scatter_plot("ceq", [("1", np.array([0.0, 1.0]), np.array([1.0, 2.0]), "")],
                     width=12, height=2, unit_x="A").plain.splitlines()
    assert s == ["ceq         ", " 2.00 │    1", " 1.00 │1    ", "      └0 1.0"]


def test_plain_log_reports_daq_status_counts() -> None:
    from rig.core.records import SampleBlock
    from rig.live import PlainLog

    clock = Clock()
    out = io.StringIO()
    log = PlainLog(1, stream=out, clock=clock)
    t = np.arange(10.0)
    log.on_block(SampleBlock(t, t, t))
    log.on_block(SampleBlock(t, t, t, overruns=1, saturated_frames=4))
    assert out.getvalue().splitlines() == [
        "[     0.0s] daq status: 1 overruns, 4 saturated frames (total 1 overruns, 4 saturated)"]
