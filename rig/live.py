"""What the operator sees while a campaign runs: a rich live view, or plain lines for headless runs.

Both are sinks (:class:`rig.sinks.Sink`) fed by the engine, and both render from one
:class:`CampaignStatus`, which follows the records: progress over the test matrix with an ETA
(mean duration of the tests finished in this session times the tests left, on an injected clock),
the current test and cycle, the latest fit (linear characterisation and every model's parameters
and errors), the interlock status (``OK`` until an event of kind ``trip`` or ``fault``
arrives; :mod:`rig.core.events`) and the lost-frame and CRC-error counts from the sample blocks.

* :class:`LiveView` draws a :mod:`rich` panel, refreshed at most every ``refresh_s`` on blocks and
  at once on tests, cycles, fits and events. ``render()`` returns the panel, so it can be printed
  to any console (that is how it is tested).
* With ``loops=True`` (``rig run`` uses it) the panel is the operator's dashboard, laid out to
  fit a terminal of 100 x 30: the force-displacement and force-velocity loops of the last cycle
  (measured, and the on-line NVEP fit evaluated over the same kinematics) in mm, mm/s and kN,
  Ceq against current for every frequency run so far (the paper's Fig. 3, growing as the
  campaign runs), and a banner for a trip or a fault: what, which device, and the rig's state
  (safe state pending, confirmed, or not confirmed). Plots: :mod:`rig.live_plots`.
* :class:`PlainLog` writes one line per test start/end, cycle, fit, event and frame loss::

      [   12.5s] test 3/54 start I0.4_f2.00: I=0.4 A f=2 Hz X0=25.4 mm
      [   13.0s] cycle I0.4_f2.00 #0 f=2 Hz samples=1000
      [   13.1s] fit I0.4_f2.00 #0 E=12.5 J Ceq=1234 N.s/m K'=567 N/m K''=890 N/m latency=3.2 ms \
                | nvep F=3.21% D=1.05%                      (one line, wrapped here)
      [   14.0s] event trip I0.4_f2.00: force 5100 N > 5000 N
      [   15.2s] test 3/54 done I0.4_f2.00: 5 cycles, lost frames 0, ETA 0:10:12
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from rig.core.events import FAULT_KINDS, TRIP_KINDS, EventKind
from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.core.sink import BaseSink, SpecLike
from rig.live_plots import loop_plot, scatter_plot
from rig.log import TestSetpoint


def _fit_notes(st: CampaignStatus) -> str:
    return (f"{st.late_fits} late fit(s) not shown, {st.nominal_f_cycles} cycle(s) at the "
            "nominal frequency")


def fmt(v: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant digits (``nan`` and ``-`` for missing)."""
    if v is None:
        return "-"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "nan"
    return f"{f:.{digits}g}"


def fmt_pct(v: Any) -> str:
    """A fraction as a percentage with two decimals (``-`` when missing)."""
    if v is None:
        return "-"
    try:
        return f"{100.0 * float(v):.2f}%"
    except (TypeError, ValueError):
        return str(v)


def fmt_duration(s: float | None) -> str:
    """Seconds as ``h:mm:ss`` (``--:--`` when unknown)."""
    if s is None or not math.isfinite(s):
        return "--:--"
    s = max(0, round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


@dataclass
class CampaignStatus:
    """The state both views show, updated record by record (no I/O)."""

    total_tests: int
    done_tests: int = 0
    clock: Callable[[], float] = time.monotonic
    started: float = 0.0
    current: TestSetpoint | None = None
    test_started: float = 0.0
    cycle_index: int | None = None
    cycles_in_test: int = 0
    samples_in_test: int = 0
    lost_frames: int = 0
    crc_errors: int = 0
    last_fit: FitRecord | None = None
    interlock: str = "OK"
    durations: list[float] = field(default_factory=list)
    events: deque[tuple[float, EventRecord]] = field(default_factory=lambda: deque(maxlen=3))
    last_cycle: CycleRecord | None = None
    loop_fit_N: np.ndarray | None = None         # NVEP force over the last cycle's motion
    ceq: dict[str, list[float]] = field(default_factory=dict)   # test -> [I, f, sum, n]
    banner: dict[str, str] | None = None         # the last trip/fault: what, device, state
    overruns: int = 0
    saturated_frames: int = 0
    late_fits: int = 0                           # fits back after their test had ended
    nominal_f_cycles: int = 0                    # cycles fitted at the nominal frequency

    def __post_init__(self) -> None:
        self.started = self.clock()

    # -- updates

    def test_start(self, spec: SpecLike) -> None:
        """A test begins."""
        self.current = TestSetpoint.from_spec(spec)
        self.test_started = self.clock()
        self.cycle_index = None
        self.cycles_in_test = 0
        self.samples_in_test = 0

    def block(self, block: SampleBlock) -> None:
        """Count samples and frame losses."""
        self.samples_in_test += len(block)
        self.lost_frames += int(block.lost_frames)
        self.crc_errors += int(block.crc_errors)
        self.overruns += int(getattr(block, "overruns", 0))
        self.saturated_frames += int(getattr(block, "saturated_frames", 0))

    def cycle(self, cycle: CycleRecord) -> None:
        """A cycle arrived."""
        self.cycle_index = int(cycle.index)
        self.cycles_in_test += 1
        self.last_cycle = cycle
        self.loop_fit_N = None

    def fit(self, fit: FitRecord) -> None:
        """A fit arrived: keep it, draw its NVEP over its cycle, add its Ceq to the map."""
        self.last_fit = fit
        cyc = self.last_cycle
        if cyc is not None and (cyc.test_id, cyc.index) == (fit.test_id, fit.cycle_index):
            self.loop_fit_N = _nvep_over(cyc, fit)
        if math.isfinite(fit.Ceq_Ns_m):
            sp = self.current if self.current is not None and \
                self.current.test_id == fit.test_id else None
            if fit.test_id not in self.ceq:
                if sp is not None:
                    i, f = sp.current_a, sp.frequency_hz
                elif cyc is not None and cyc.test_id == fit.test_id:
                    i, f = cyc.current_a, cyc.frequency_hz
                else:
                    return
                self.ceq[fit.test_id] = [float(i), float(f), 0.0, 0.0]
            entry = self.ceq[fit.test_id]
            entry[2] += float(fit.Ceq_Ns_m)
            entry[3] += 1.0

    def event(self, event: EventRecord) -> None:
        """Remember the event; trips and faults change the interlock status."""
        self.events.append((self.elapsed, event))
        if event.kind == EventKind.LATE_FIT:
            self.late_fits += 1
        elif event.kind == EventKind.FREQUENCY_FALLBACK:
            self.nominal_f_cycles += 1
        if event.kind in TRIP_KINDS:
            self.interlock = f"TRIPPED: {event.message}"
        elif event.kind in FAULT_KINDS:
            self.interlock = f"FAULT: {event.message}"
        if event.kind in TRIP_KINDS + FAULT_KINDS:
            self.banner = {"kind": "TRIP" if event.kind in TRIP_KINDS else "FAULT",
                           "what": event.message, "device": _device_of(event),
                           "state": "motion stopping: safe state pending",
                           "test": event.test_id or "-"}
        elif event.kind == EventKind.SAFE_STATE and self.banner is not None:
            ok = bool(event.data.get("confirmed", False))
            self.banner["state"] = ("safe: actuator stopped and disabled, coil at 0 A and "
                                    "off, DAQ stopped" if ok else
                                    f"NOT SAFE: {event.message}")

    def test_end(self, completed: bool) -> None:
        """The test in progress ended."""
        if completed:
            self.done_tests += 1
            self.durations.append(self.clock() - self.test_started)
        self.current = None

    # -- derived

    @property
    def elapsed(self) -> float:
        """Seconds since the view started."""
        return self.clock() - self.started

    @property
    def test_number(self) -> int:
        """1-based number of the test in progress (or of the next one)."""
        return min(self.done_tests + 1, max(self.total_tests, 1))

    @property
    def eta_s(self) -> float | None:
        """Seconds left: mean finished-test duration x tests left, minus the current test's."""
        if not self.durations:
            return None
        mean = sum(self.durations) / len(self.durations)
        left = max(self.total_tests - self.done_tests, 0) * mean
        if self.current is not None:
            left -= self.clock() - self.test_started
        return max(left, 0.0)

    @property
    def fraction(self) -> float:
        """Fraction of the matrix complete."""
        return self.done_tests / self.total_tests if self.total_tests else 0.0


# which device a trip of each limit comes from (the engine names the limit before a colon)
_LIMIT_DEVICES = {
    "force": "daq (load cell)", "stroke": "daq (LVDT)", "current": "daq (coil current monitor)",
    "temperature": "daq (thermocouple)", "lost frames": "daq", "heartbeat": "actuator",
    "motion": "actuator", "DAQ": "daq", "DAQ link lost": "daq",
}


def _device_of(event: EventRecord) -> str:
    dev = event.data.get("device") if isinstance(event.data, Mapping) else None
    if dev:
        return str(dev)
    head = event.message.split(":", 1)[0].strip()
    for name in ("actuator", "supply", "daq"):
        if head == name or head.startswith(name + " "):
            return name
    return _LIMIT_DEVICES.get(head, "-")


def _nvep_over(cycle: CycleRecord, fit: FitRecord) -> np.ndarray | None:
    """The fitted NVEP force along the cycle's measured motion (``None`` without one)."""
    m = fit.models.get("nvep") if isinstance(fit.models, Mapping) else None
    if not isinstance(m, Mapping) or not isinstance(m.get("params"), Mapping):
        return None
    from rig.analysis.models import Motion, model_force

    try:
        motion = Motion(np.asarray(cycle.t), np.asarray(cycle.x_m), np.asarray(cycle.v_m_s),
                        np.asarray(cycle.a_m_s2))
        return np.asarray(model_force("nvep", motion, dict(m["params"]),
                                      float(m.get("offset_N", 0.0) or 0.0)))
    except (KeyError, ValueError, TypeError):
        return None


def _setpoint_text(sp: TestSetpoint) -> str:
    return (f"I={fmt(sp.current_a)} A f={fmt(sp.frequency_hz)} Hz "
            f"X0={fmt(sp.amplitude_m * 1e3)} mm")


def _linear_text(fit: FitRecord) -> str:
    return (f"E={fmt(fit.energy_J)} J Ceq={fmt(fit.Ceq_Ns_m)} N.s/m "
            f"K'={fmt(fit.Kstorage_N_m)} N/m K''={fmt(fit.Kloss_N_m)} N/m "
            f"latency={fmt(fit.latency_s * 1e3, 3)} ms")


def _models(fit: FitRecord) -> list[tuple[str, Mapping[str, Any]]]:
    return [(str(k), v) for k, v in fit.models.items() if isinstance(v, Mapping)]


class LiveView(BaseSink):
    """A rich live panel of the campaign (see the module docstring)."""

    def __init__(
        self,
        total_tests: int,
        *,
        completed_tests: int = 0,
        console: Console | None = None,
        clock: Callable[[], float] = time.monotonic,
        live: bool = True,
        refresh_s: float = 0.25,
        title: str = "rig campaign",
        loops: bool = False,
    ) -> None:
        self.loops = loops
        self.status = CampaignStatus(total_tests, completed_tests, clock)
        self.console = console or Console(stderr=True)
        self.title = title
        self._clock = clock
        self._refresh_s = refresh_s
        self._last = -math.inf
        self._want_live = live
        self._live: Live | None = None  # started by the first record, not here

    # -- rendering

    def render(self) -> RenderableType:
        """The panel as it stands now."""
        if self.loops:
            return self.render_dashboard(min(max(self.console.width, 80), 140))
        st = self.status
        bar = Table.grid(padding=(0, 1))
        bar.add_row(
            ProgressBar(total=max(st.total_tests, 1), completed=st.done_tests, width=30),
            Text(f"{st.done_tests}/{st.total_tests} tests {100 * st.fraction:.0f}%  "
                 f"elapsed {fmt_duration(st.elapsed)}  ETA {fmt_duration(st.eta_s)}"),
        )
        info = Table.grid(padding=(0, 2))
        info.add_column(style="bold")
        info.add_column()
        if st.current is not None:
            info.add_row("test", f"{st.current.test_id} ({st.test_number}/{st.total_tests})  "
                         + _setpoint_text(st.current))
            cyc = "-" if st.cycle_index is None else str(st.cycle_index)
            info.add_row("cycle", f"{cyc}  ({st.cycles_in_test} this test, "
                         f"{st.samples_in_test} samples)")
        else:
            info.add_row("test", "-")
        style = "green" if st.interlock == "OK" else "bold red"
        info.add_row("interlocks", Text(st.interlock, style=style))
        info.add_row("lost frames", f"{st.lost_frames}  (CRC errors {st.crc_errors})")
        if st.late_fits or st.nominal_f_cycles:
            info.add_row("fit notes", _fit_notes(st))
        parts: list[RenderableType] = [bar, info]
        fit = st.last_fit
        if fit is not None:
            info.add_row("last fit", f"{fit.test_id} cycle {fit.cycle_index}: "
                         + _linear_text(fit))
            table = Table(box=None, pad_edge=False, show_edge=False)
            for col in ("model", "parameters", "force err", "damping err", "converged"):
                table.add_column(col)
            for name, m in _models(fit):
                params = m.get("params") or {}
                ptext = "  ".join(f"{k}={fmt(v)}" for k, v in dict(params).items())
                conv = m.get("converged")
                table.add_row(name, ptext, fmt_pct(m.get("force_error")),
                              fmt_pct(m.get("damping_error")),
                              "-" if conv is None else ("yes" if conv else "NO"))
            parts.append(table)
        for t, ev in st.events:
            who = f" {ev.test_id}" if ev.test_id else ""
            parts.append(Text(f"[{t:7.1f}s] {ev.kind}{who}: {ev.message}",
                              style="red" if ev.kind in TRIP_KINDS + FAULT_KINDS else ""))
        return Panel(Group(*parts), title=self.title, expand=True)

    def render_dashboard(self, width: int = 100) -> RenderableType:
        """The operator's dashboard (``loops=True``): at most 30 lines of ``width`` columns."""
        st = self.status
        inner = width - 4
        out: list[RenderableType] = []
        head = Table.grid(padding=(0, 1))
        head.add_row(
            ProgressBar(total=max(st.total_tests, 1), completed=st.done_tests, width=24),
            Text(f"{st.done_tests}/{st.total_tests} tests {100 * st.fraction:.0f}%  "
                 f"elapsed {fmt_duration(st.elapsed)}  ETA {fmt_duration(st.eta_s)}"),
        )
        out.append(head)
        if st.current is not None:
            cyc = "-" if st.cycle_index is None else str(st.cycle_index)
            line = (f"test {st.current.test_id} ({st.test_number}/{st.total_tests})  "
                    f"{_setpoint_text(st.current)}  cycle {cyc} ({st.cycles_in_test} this test)")
        else:
            line = "test -"
        out.append(Text(line[:inner], no_wrap=True, overflow="ellipsis"))
        frames = (f"lost frames {st.lost_frames} (CRC {st.crc_errors}, overruns {st.overruns},"
                  f" saturated {st.saturated_frames})")
        if st.late_fits or st.nominal_f_cycles:
            frames += f"  {_fit_notes(st)}"
        style = "green" if st.interlock == "OK" else "bold red"
        status = Text("interlocks ")
        status.append("OK" if st.interlock == "OK" else st.interlock.split(":", 1)[0],
                      style=style)
        status.append(f"   {frames}")
        out.append(status)
        if st.banner is not None:
            b = st.banner
            ban = Text(no_wrap=True, overflow="ellipsis", style="bold white on red")
            ban.append(f" {b['kind']} ({b['test']}): {b['what']}"[:inner].ljust(inner))
            ban.append("\n")
            ban.append(f" device: {b['device']}   rig: {b['state']}"[:inner].ljust(inner))
            out.append(ban)
        fit = st.last_fit
        if fit is not None:
            out.append(Text(f"fit {fit.test_id} #{fit.cycle_index}: {_linear_text(fit)}"[:inner],
                            no_wrap=True, overflow="ellipsis"))
        out.append(self._plots(inner))
        if fit is not None:
            for name, m in _models(fit)[:5]:
                params = m.get("params") or {}
                conv = m.get("converged")
                ptext = " ".join(f"{k}={fmt(v, 3)}" for k, v in dict(params).items())
                flag = "" if conv is None or conv else " NOT CONVERGED"
                out.append(Text(f"{name[:20]:20s} F {fmt_pct(m.get('force_error')):>7s}  "
                                f"D {fmt_pct(m.get('damping_error')):>7s}{flag}  {ptext}"[:inner],
                                no_wrap=True, overflow="ellipsis"))
        if st.events:
            t, ev = st.events[-1]
            who = f" {ev.test_id}" if ev.test_id else ""
            out.append(Text(f"[{t:7.1f}s] {ev.kind}{who}: {ev.message}"[:inner], no_wrap=True,
                            overflow="ellipsis",
                            style="red" if ev.kind in TRIP_KINDS + FAULT_KINDS else ""))
        return Panel(Group(*out), title=self.title, width=width)

    def _plots(self, inner: int) -> RenderableType:
        st = self.status
        w = (inner - 2) // 3
        h = 11
        cyc = st.last_cycle
        if cyc is not None and len(cyc.t):
            x_mm = np.asarray(cyc.x_m) * 1e3
            v_mm = np.asarray(cyc.v_m_s) * 1e3
            f_kn = np.asarray(cyc.F_N) * 1e-3
            fx = [(x_mm, f_kn, "cyan")]
            fv = [(v_mm, f_kn, "cyan")]
            tag = f"#{cyc.index}"
            if st.loop_fit_N is not None and len(st.loop_fit_N) == len(x_mm):
                fx.append((x_mm, st.loop_fit_N * 1e-3, "magenta"))
                fv.append((v_mm, st.loop_fit_N * 1e-3, "magenta"))
                tag += " +nvep"
            a = loop_plot(f"F [kN] vs x  {tag}", fx, width=w, height=h, unit_x="mm")
            b = loop_plot(f"F [kN] vs v  {tag}", fv, width=w, height=h, unit_x="mm/s")
        else:
            a = Text("F-x loop: no cycle yet".ljust(w))
            b = Text("F-v loop: no cycle yet".ljust(w))
        c = self._ceq_plot(w, h)
        grid = Table.grid(padding=(0, 1))
        for _ in range(3):
            grid.add_column(width=w, no_wrap=True)
        grid.add_row(a, b, c)
        return grid

    def _ceq_plot(self, w: int, h: int) -> RenderableType:
        pts = self.status.ceq
        if not pts:
            return Text("Ceq vs I: no fit yet".ljust(w))
        freqs = sorted({round(v[1], 6) for v in pts.values()})
        markers = "123456789abcdefghijklmnopqrstuvwxyz"
        styles = ("yellow", "green", "cyan", "magenta", "blue", "red", "white")
        series = []
        for k, f in enumerate(freqs):
            rows = sorted((v[0], v[2] / v[3] * 1e-3) for v in pts.values()
                          if round(v[1], 6) == f and v[3] > 0)
            series.append((markers[k % len(markers)], np.array([r[0] for r in rows]),
                           np.array([r[1] for r in rows]), styles[k % len(styles)]))
        legend = " ".join(f"{markers[k % len(markers)]}={fmt(f, 3)}" for k, f in enumerate(freqs))
        title = f"Ceq [kN.s/m] vs I  {legend} Hz"
        if len(title) > w:
            title = f"Ceq [kN.s/m] vs I ({len(freqs)} f)"
        return scatter_plot(title, series, width=w, height=h, unit_x="A")

    def _update(self, force: bool) -> None:
        if not self._want_live:
            return
        if self._live is None:
            self._live = Live(console=self.console, auto_refresh=False, transient=False,
                              get_renderable=self.render)
            self._live.start()
        now = self._clock()
        if force or now - self._last >= self._refresh_s:
            self._last = now
            self._live.refresh()

    # -- sink

    def on_test_start(self, spec: SpecLike) -> None:
        """Show the new test."""
        self.status.test_start(spec)
        self._update(True)

    def on_block(self, block: SampleBlock) -> None:
        """Count samples and losses (refresh throttled)."""
        self.status.block(block)
        self._update(block.lost_frames > 0 or block.crc_errors > 0)

    def on_cycle(self, cycle: CycleRecord) -> None:
        """Show the cycle."""
        self.status.cycle(cycle)
        self._update(True)

    def on_fit(self, fit: FitRecord) -> None:
        """Show the fit."""
        self.status.fit(fit)
        self._update(True)

    def on_event(self, event: EventRecord) -> None:
        """Show the event."""
        self.status.event(event)
        self._update(True)

    def on_test_end(self, test_id: str, completed: bool) -> None:
        """Count the test."""
        self.status.test_end(completed)
        self._update(True)

    def close(self) -> None:
        """Draw the final state and stop the live display."""
        self._want_live = False
        if self._live is not None:
            self._live.refresh()
            self._live.stop()
            self._live = None


class PlainLog(BaseSink):
    """One line per test, cycle, fit, event and frame loss, for headless runs and log files."""

    def __init__(
        self,
        total_tests: int,
        *,
        completed_tests: int = 0,
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.status = CampaignStatus(total_tests, completed_tests, clock)
        self.stream = stream if stream is not None else sys.stdout
        self.reader_gone = False

    def _line(self, text: str) -> None:
        if self.reader_gone:
            return
        try:
            self.stream.write(f"[{self.status.elapsed:8.1f}s] {text}\n")
            self.stream.flush()
        except BrokenPipeError:
            # the reader went away (``rig run ... | head``): the view ends, the campaign and
            # its log go on
            self.reader_gone = True

    def on_test_start(self, spec: SpecLike) -> None:
        """``test N/M start ID: setpoints``."""
        st = self.status
        st.test_start(spec)
        assert st.current is not None
        self._line(f"test {st.test_number}/{st.total_tests} start {st.current.test_id}: "
                   + _setpoint_text(st.current))

    def on_block(self, block: SampleBlock) -> None:
        """A line only when frames were lost or failed their CRC."""
        self.status.block(block)
        if block.lost_frames or block.crc_errors:
            self._line(f"lost frames {block.lost_frames} crc errors {block.crc_errors} "
                       f"(total {self.status.lost_frames} lost, {self.status.crc_errors} crc)")
        over, sat = getattr(block, "overruns", 0), getattr(block, "saturated_frames", 0)
        if over or sat:
            self._line(f"daq status: {over} overruns, {sat} saturated frames (total "
                       f"{self.status.overruns} overruns, {self.status.saturated_frames} "
                       f"saturated)")

    def on_cycle(self, cycle: CycleRecord) -> None:
        """``cycle ID #k f=.. Hz samples=..``."""
        self.status.cycle(cycle)
        self._line(f"cycle {cycle.test_id} #{cycle.index} f={fmt(cycle.frequency_hz)} Hz "
                   f"samples={len(cycle.t)}")

    def on_fit(self, fit: FitRecord) -> None:
        """``fit ID #k E=.. Ceq=.. K'=.. K''=.. latency=.. | model F=..% D=..%``."""
        self.status.fit(fit)
        models = " ".join(
            f"{name} F={fmt_pct(m.get('force_error'))} D={fmt_pct(m.get('damping_error'))}"
            + ("" if m.get("converged", True) else " NOT-CONVERGED")
            for name, m in _models(fit)
        )
        self._line(f"fit {fit.test_id} #{fit.cycle_index} {_linear_text(fit)}"
                   + (f" | {models}" if models else ""))

    def on_event(self, event: EventRecord) -> None:
        """``event KIND [ID]: message``."""
        self.status.event(event)
        who = f" {event.test_id}" if event.test_id else ""
        self._line(f"event {event.kind}{who}: {event.message}")

    def on_test_end(self, test_id: str, completed: bool) -> None:
        """``test N/M done|INCOMPLETE ID: k cycles, lost frames n, ETA h:mm:ss``."""
        st = self.status
        n = st.test_number
        cycles = st.cycles_in_test
        st.test_end(completed)
        word = "done" if completed else "INCOMPLETE"
        self._line(f"test {n}/{st.total_tests} {word} {test_id}: {cycles} cycles, "
                   f"lost frames {st.lost_frames}, ETA {fmt_duration(st.eta_s)}")

    def close(self) -> None:
        """``campaign end: d/M tests complete, interlocks ...``."""
        st = self.status
        self._line(f"campaign end: {st.done_tests}/{st.total_tests} tests complete, "
                   f"interlocks {st.interlock}, lost frames {st.lost_frames}")
