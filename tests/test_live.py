"""The live view (rich) and the plain log, on an injected clock."""

from __future__ import annotations

import io

import numpy as np
from rich.console import Console

from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.core.sink import Sink
from rig.live import CampaignStatus, LiveView, PlainLog, fmt_duration
from rig.log import TestSetpoint


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


MODELS = {
    "nvep": {"params": {"k1": 1234.5678, "c0": 0.0123456}, "force_error": 0.03214,
             "damping_error": 0.0105, "converged": True},
    "bingham": {"params": {"fc": 321.0, "c0": 987.0}, "force_error": 0.0871,
                "damping_error": 0.2, "converged": False},
}


def _feed(sink: Sink, clock: Clock) -> None:
    """Two tests of a 5-test matrix (one already done before): 10 s each, a trip in the second."""
    t = np.arange(100) / 100
    for n, tid in enumerate(("I0.4_f2.00", "I0.6_f2.00")):
        sink.on_test_start(TestSetpoint(tid, 0.4 + 0.2 * n, 2.0, 0.0254))
        clock.t += 1.0
        sink.on_block(SampleBlock(t, t, t, lost_frames=0))
        sink.on_block(SampleBlock(t, t, t, lost_frames=3 * n, crc_errors=n))
        sink.on_cycle(CycleRecord(tid, 0, t[:50], t[:50], t[:50], t[:50], t[:50], 2.0, 0.4))
        clock.t += 0.5
        sink.on_fit(FitRecord(tid, 0, 12.5, 1234.0, 567.0, 890.0, MODELS, latency_s=0.0032))
        if n == 1:
            sink.on_event(EventRecord(0.0, "trip", "force 5100 N > 5000 N", tid))
        clock.t += 8.5
        sink.on_test_end(tid, True)


def test_plain_lines_exact() -> None:
    clock = Clock()
    out = io.StringIO()
    log = PlainLog(5, completed_tests=1, stream=out, clock=clock)
    _feed(log, clock)
    log.close()
    fit = ("E=12.5 J Ceq=1234 N.s/m K'=567 N/m K''=890 N/m latency=3.2 ms | "
           "nvep F=3.21% D=1.05% bingham F=8.71% D=20.00% NOT-CONVERGED")
    assert out.getvalue().splitlines() == [
        "[     0.0s] test 2/5 start I0.4_f2.00: I=0.4 A f=2 Hz X0=25.4 mm",
        "[     1.0s] cycle I0.4_f2.00 #0 f=2 Hz samples=50",
        f"[     1.5s] fit I0.4_f2.00 #0 {fit}",
        "[    10.0s] test 2/5 done I0.4_f2.00: 1 cycles, lost frames 0, ETA 0:00:30",
        "[    10.0s] test 3/5 start I0.6_f2.00: I=0.6 A f=2 Hz X0=25.4 mm",
        "[    11.0s] lost frames 3 crc errors 1 (total 3 lost, 1 crc)",
        "[    11.0s] cycle I0.6_f2.00 #0 f=2 Hz samples=50",
        f"[    11.5s] fit I0.6_f2.00 #0 {fit}",
        "[    11.5s] event trip I0.6_f2.00: force 5100 N > 5000 N",
        "[    20.0s] test 3/5 done I0.6_f2.00: 1 cycles, lost frames 3, ETA 0:00:20",
        "[    20.0s] campaign end: 3/5 tests complete, interlocks TRIPPED: force 5100 N > "
        "5000 N, lost frames 3",
    ]


def test_eta_and_durations() -> None:
    clock = Clock()
    st = CampaignStatus(10, 2, clock)
    assert st.eta_s is None and fmt_duration(st.eta_s) == "--:--"
    for _ in range(2):
        st.test_start(TestSetpoint("a", 0, 1, 0.01))
        clock.t += 30.0
        st.test_end(True)
    st.test_start(TestSetpoint("b", 0, 1, 0.01))
    clock.t += 12.0
    assert st.eta_s == 6 * 30.0 - 12.0  # 6 tests left (current included), 12 s into one
    assert fmt_duration(st.eta_s) == "0:02:48" and fmt_duration(3725.4) == "1:02:05"
    st.test_end(False)  # an incomplete test does not count as done nor as a duration
    assert st.done_tests == 4 and st.durations == [30.0, 30.0]


def _render(view: LiveView, width: int = 140) -> str:
    buf = io.StringIO()
    Console(file=buf, width=width, color_system=None).print(view.render())
    return buf.getvalue()


def test_rich_view_shows_the_numbers() -> None:
    clock = Clock()
    view = LiveView(5, completed_tests=1, console=Console(file=io.StringIO()), clock=clock,
                    live=False)
    _feed(view, clock)
    view.on_test_start(TestSetpoint("I0.8_f2.25", 0.8, 2.25, 0.0254))
    clock.t += 2.0
    view.on_block(SampleBlock(np.arange(40.0), np.arange(40.0), np.arange(40.0)))
    view.on_cycle(CycleRecord("I0.8_f2.25", 4, np.arange(3.0), np.arange(3.0), np.arange(3.0),
                              np.arange(3.0), np.arange(3.0), 2.25, 0.8))
    text = _render(view)
    assert "3/5 tests 60%" in text and "elapsed 0:00:22" in text and "ETA 0:00:18" in text
    assert "I0.8_f2.25 (4/5)  I=0.8 A f=2.25 Hz X0=25.4 mm" in text
    assert "4  (1 this test, 40 samples)" in text
    assert "TRIPPED: force 5100 N > 5000 N" in text
    assert "3  (CRC errors 1)" in text
    assert ("I0.6_f2.00 cycle 0: E=12.5 J Ceq=1234 N.s/m K'=567 N/m K''=890 N/m "
            "latency=3.2 ms") in text
    nvep = next(ln for ln in text.splitlines() if "nvep" in ln)
    assert "k1=1235" in nvep and "c0=0.01235" in nvep and "3.21%" in nvep and "1.05%" in nvep
    assert nvep.rstrip(" │").endswith("yes")
    bingham = next(ln for ln in text.splitlines() if "bingham" in ln)
    assert "fc=321" in bingham and "8.71%" in bingham and "20.00%" in bingham
    assert bingham.rstrip(" │").endswith("NO")
    assert "[   11.5s] trip I0.6_f2.00: force 5100 N > 5000 N" in text


def test_rich_view_before_any_test_and_live_mode() -> None:
    clock = Clock()
    view = LiveView(54, console=Console(file=io.StringIO()), clock=clock, live=False)
    text = _render(view)
    assert "0/54 tests 0%" in text and "ETA --:--" in text
    assert "interlocks   OK" in text and "lost frames  0  (CRC errors 0)" in text
    # live mode on a non-terminal console: the final panel is written when it stops
    buf = io.StringIO()
    live = LiveView(5, completed_tests=1, console=Console(file=buf, width=140,
                                                          color_system=None), clock=clock)
    _feed(live, clock)
    live.close()
    out = buf.getvalue()
    assert "3/5 tests 60%" in out and "ETA 0:00:20" in out
    assert "TRIPPED: force 5100 N > 5000 N" in out
