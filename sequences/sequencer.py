"""The sequencer: a campaign becomes a plan, a sequence of step messages that an engine runs.

A plan is plain data. :func:`plan` yields frozen step records; :class:`rig.engine.Engine`
carries them out on the rig, :func:`check_envelope` walks the same plan against the safety
envelope before anything is energised, and :func:`dry_run` walks it to show what would happen
and how long it would take, without hardware. Nothing here does I/O.

The plan of a campaign::

    Initialize()                          bring the devices up (safe first), stream the DAQ
    per test, in the campaign's run order (tests already complete are left out):
        BeginTest(spec)                   the test's records start here
        SetCurrent(I)                     ramped by the supply at its slew rate
        StartMotion(X, f)                 sine of amplitude X at frequency f
        Settle(min_cycles, max_cycles, tolerance)
                                          until cycle-to-cycle changes are below tolerance
        Record(cycles=N)                  N whole cycles, each identified on line
        | Record(duration_s=d, step_to_a=I1)   current-step test: the current is switched
                                          to I1 at the first recorded sample
        StopMotion()                      stop and wait until the rod is still
      a program test instead: BeginTest, SetCurrent(I), PlayProgram(program), EndTest
                                          (the drive plays it; its samples are recorded,
                                          no cycles: it is identified offline, in the
                                          time domain)
        EndTest(test_id)                  after every fit of the test
        SetCurrent(0), Pause(s, "cooling")   between tests, when cooling_pause_s > 0
    Finish()                              coil off, actuator stopped and disabled, DAQ stopped

Settling: a cycle is steady when its amplitude, peak-to-peak force and equivalent damping
each differ from the previous cycle's by less than ``tolerance`` (relative), and at least
``settle_cycles`` whole cycles have run since the motion started. After ``max_cycles`` the
engine records anyway and reports a ``settle_timeout`` event.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from rig.core.config import Limits, ProgramConfig
from rig.core.errors import LimitError
from sequences.campaign import CHECK_RATE_HZ, Campaign, TestSpec
from sequences.programs import Program, check_program, render

__all__ = [
    "BeginTest",
    "DryRun",
    "EndTest",
    "EnvelopeSummary",
    "Finish",
    "ForceEstimate",
    "Initialize",
    "Pause",
    "PlanOptions",
    "PlayProgram",
    "Record",
    "SetCurrent",
    "Settle",
    "StartMotion",
    "Step",
    "StopMotion",
    "check_envelope",
    "dry_run",
    "model_peak_force",
    "plan",
    "steps_for_test",
]

# (current A, frequency Hz, amplitude m) -> estimated peak |force| N
ForceEstimate = Callable[[float, float, float], float]


# ----------------------------------------------------------------------------- steps


@dataclass(frozen=True)
class Step:
    """Base of every step message."""

    def describe(self) -> str:
        """One line for a dry run."""
        return type(self).__name__


@dataclass(frozen=True)
class Initialize(Step):
    """Bring the devices up.

    Safe state first, a latched drive fault cleared, coil output on at 0 A, DAQ streaming,
    drive enabled (no motion).
    """

    def describe(self) -> str:
        """One line for a dry run."""
        return "initialize devices (safe state, identify, output on at 0 A, DAQ on, enable)"


@dataclass(frozen=True)
class BeginTest(Step):
    """A test begins; its records (samples, cycles, fits, events) follow."""

    spec: TestSpec

    def describe(self) -> str:
        """One line for a dry run."""
        s = self.spec
        if s.program is not None:
            return (f"begin test {s.index + 1} {s.test_id} ({s.program.kind} program): "
                    f"I={s.current_a:g} A, {s.record_s:.3g} s, peak {s.amplitude_m * 1e3:.3g} mm")
        return (f"begin test {s.index + 1} {s.test_id} ({s.kind}): I={s.current_a:g} A "
                f"f={s.frequency_hz:g} Hz X={s.amplitude_m * 1e3:g} mm")


@dataclass(frozen=True)
class SetCurrent(Step):
    """Ramp the coil current to ``current_a`` (the supply limits the slew rate)."""

    current_a: float

    def describe(self) -> str:
        """One line for a dry run."""
        return f"ramp coil current to {self.current_a:g} A"


@dataclass(frozen=True)
class StartMotion(Step):
    """Start a sine of ``amplitude_m`` at ``frequency_hz``."""

    amplitude_m: float
    frequency_hz: float

    def describe(self) -> str:
        """One line for a dry run."""
        return f"start sine {self.amplitude_m * 1e3:g} mm at {self.frequency_hz:g} Hz"


@dataclass(frozen=True)
class Settle(Step):
    """Run until the cycles are steady (see the module docstring)."""

    min_cycles: int
    max_cycles: int
    tolerance: float

    def describe(self) -> str:
        """One line for a dry run."""
        return (f"settle: >= {self.min_cycles} cycles, steady within {100 * self.tolerance:g} %"
                f", at most {self.max_cycles} cycles")


@dataclass(frozen=True)
class Record(Step):
    """Record ``cycles`` whole cycles, or ``duration_s`` of motion (current-step tests).

    With ``step_to_a`` the coil current is switched to that value at the first recorded sample.
    """

    cycles: int | None = None
    duration_s: float | None = None
    step_to_a: float | None = None

    def __post_init__(self) -> None:
        if (self.cycles is None) == (self.duration_s is None):
            raise ValueError("Record needs exactly one of cycles and duration_s")

    def describe(self) -> str:
        """One line for a dry run."""
        what = f"{self.cycles} cycles" if self.cycles is not None else f"{self.duration_s:g} s"
        step = f", current stepped to {self.step_to_a:g} A at the start" \
            if self.step_to_a is not None else ""
        return f"record {what}{step}"


@dataclass(frozen=True)
class PlayProgram(Step):
    """Play a displacement program once, recording every sample, then stop.

    The engine renders it at the drive's rate, checks it against the envelope again, hands
    it to the drive (:mod:`rig.engine.program`) and records until it has finished.
    """

    program: Program

    def describe(self) -> str:
        """One line for a dry run."""
        return f"play {self.program.kind} program and record it"


@dataclass(frozen=True)
class StopMotion(Step):
    """Stop the motion and wait until the rod is still."""

    def describe(self) -> str:
        """One line for a dry run."""
        return "stop motion"


@dataclass(frozen=True)
class EndTest(Step):
    """The test is complete once every fit of it has arrived."""

    test_id: str

    def describe(self) -> str:
        """One line for a dry run."""
        return f"end test {self.test_id}"


@dataclass(frozen=True)
class Pause(Step):
    """Wait ``seconds`` with the actuator stopped (the DAQ keeps watching, at a low rate)."""

    seconds: float
    reason: str = "cooling"

    def describe(self) -> str:
        """One line for a dry run."""
        return f"pause {self.seconds:g} s ({self.reason})"


@dataclass(frozen=True)
class Finish(Step):
    """End of the campaign: coil off, actuator stopped and disabled, DAQ stopped."""

    def describe(self) -> str:
        """One line for a dry run."""
        return "finish (coil off, actuator disabled, DAQ stopped)"


# ----------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class PlanOptions:
    """How tests are run, beyond what the campaign file says.

    ``settle_tolerance`` is the largest relative cycle-to-cycle change of amplitude, peak-to-peak
    force and equivalent damping for a steady cycle; ``settle_timeout_cycles`` the cycles allowed
    beyond ``settle_cycles`` before the engine records anyway.
    """

    settle_tolerance: float = 0.02
    settle_timeout_cycles: int = 12

    def __post_init__(self) -> None:
        if not (0.0 < self.settle_tolerance < 1.0):
            raise ValueError("settle_tolerance must be in (0, 1)")
        if self.settle_timeout_cycles < 0:
            raise ValueError("settle_timeout_cycles must be >= 0")


def steps_for_test(spec: TestSpec, options: PlanOptions) -> list[Step]:
    """The steps of one test, from :class:`BeginTest` to :class:`EndTest`."""
    if spec.kind == "program":
        assert spec.program is not None
        return [BeginTest(spec), SetCurrent(spec.current_a), PlayProgram(spec.program),
                EndTest(spec.test_id)]
    first_a = spec.step_from_a if spec.step_from_a is not None else spec.current_a
    steps: list[Step] = [
        BeginTest(spec),
        SetCurrent(first_a),
        StartMotion(spec.amplitude_m, spec.frequency_hz),
        Settle(spec.settle_cycles, spec.settle_cycles + options.settle_timeout_cycles,
               options.settle_tolerance),
    ]
    if spec.kind == "current_step":
        assert spec.duration_s is not None
        steps.append(Record(duration_s=spec.duration_s, step_to_a=spec.current_a))
    else:
        steps.append(Record(cycles=spec.record_cycles))
    steps += [StopMotion(), EndTest(spec.test_id)]
    return steps


def plan(campaign: Campaign, *, skip: Iterable[str] = (),
         options: PlanOptions | None = None) -> Iterator[Step]:
    """The campaign as steps, leaving out the tests whose ids are in ``skip`` (complete ones)."""
    options = options or PlanOptions()
    done = set(skip)
    todo = [s for s in campaign.tests() if s.test_id not in done]
    yield Initialize()
    for k, spec in enumerate(todo):
        yield from steps_for_test(spec, options)
        if campaign.cooling_pause_s > 0 and k < len(todo) - 1:
            yield SetCurrent(0.0)
            yield Pause(campaign.cooling_pause_s, "cooling")
    yield Finish()


# ----------------------------------------------------------------------------- the envelope


@dataclass(frozen=True)
class EnvelopeSummary:
    """The extremes a campaign asks of the rig (what :func:`check_envelope` checked)."""

    tests: int
    max_amplitude_m: float
    max_frequency_hz: float
    max_velocity_m_s: float
    max_current_a: float
    max_force_estimate_n: float | None
    min_current_a: float = 0.0


def model_peak_force(model: str, params_at: Callable[[float, float], Mapping[str, float]],
                     margin: float = 1.25, points: int = 720) -> ForceEstimate:
    """A peak-force estimate from a damper model: the model's peak over one sine cycle.

    ``params_at(current_a, frequency_hz)`` gives the model's parameters (for example from an
    earlier identification, or a simulator's parameter laws). The result is multiplied by
    ``margin`` for what the model leaves out (friction, gas spring, inertia, servo overshoot).
    """
    from rig.analysis.models import MODELS, Motion

    if model not in MODELS:
        raise ValueError(f"unknown damper model {model!r}")
    spec = MODELS[model]

    def estimate(current_a: float, frequency_hz: float, amplitude_m: float) -> float:
        w = 2.0 * math.pi * frequency_hz
        t = np.arange(points) / (points * frequency_hz)
        m = Motion(t, amplitude_m * np.sin(w * t), amplitude_m * w * np.cos(w * t),
                   -amplitude_m * w * w * np.sin(w * t))
        f = spec.force(m, params_at(current_a, frequency_hz))
        return float(margin * np.max(np.abs(f)))

    return estimate


@dataclass
class _Walk:
    current_a: float = 0.0
    peak_current: float = 0.0
    min_current: float = 0.0
    max_amp: float = 0.0
    max_freq: float = 0.0
    max_vel: float = 0.0
    max_force: float | None = None
    tests: int = 0
    problems: list[str] = field(default_factory=list)


def program_problem(program: Program, limits: Limits, currents: Iterable[float],
                    force_estimate: ForceEstimate | None = None,
                    drive: ProgramConfig | None = None) -> tuple[str | None, dict[str, float]]:
    """Why a program leaves the envelope (``None`` if it does not), and its peaks.

    The whole history is checked (:func:`sequences.programs.check_program`: stroke, velocity,
    ``limits.max_accel_m_s2``, duration against ``max_test_s``); with a ``force_estimate``, the
    force at each current is that of a sine with the program's peak stroke and peak velocity.
    """
    rate_hz = drive.rate_hz if drive is not None else CHECK_RATE_HZ
    try:
        t, x = render(program, rate_hz)
        peaks = check_program(t, x, limits, max_accel_m_s2=limits.max_accel_m_s2)
        limits.check_duration(float(t[-1]), f"a {program.kind} program", "max_test_s")
    except LimitError as err:
        return f"{program.kind} program: {err}", {}
    if drive is not None and drive.table is not None and drive.kind == "table" \
            and len(x) > drive.table.capacity:
        return (f"{program.kind} program: waveform table of {len(x)} points exceeds the "
                f"drive's buffer of {drive.table.capacity} points (at [actuator.program] "
                f"rate_hz = {drive.rate_hz:g}); shorten the program or lower the rate"), {}
    peaks.pop("force_N", None)
    if force_estimate is not None and peaks["stroke_m"] > 0:
        f_eq = peaks["velocity_m_s"] / (2.0 * math.pi * peaks["stroke_m"])
        for a in currents:
            f = force_estimate(a, f_eq, peaks["stroke_m"])
            peaks["force_N"] = max(peaks.get("force_N", 0.0), f)
            if not f <= limits.max_force_N:
                return (f"{program.kind} program: estimated peak force {f:.0f} N at {a:g} A "
                        f"(peak velocity {peaks['velocity_m_s']:.3g} m/s, stroke "
                        f"{peaks['stroke_m'] * 1e3:.3g} mm) exceeds limits.max_force_N = "
                        f"{limits.max_force_N:g}"), peaks
    return None, peaks


def check_envelope(campaign: Campaign, limits: Limits,
                   force_estimate: ForceEstimate | None = None,
                   options: PlanOptions | None = None, *,
                   program: ProgramConfig | None = None) -> EnvelopeSummary:
    """Walk the whole plan and refuse it if any step would leave the safety envelope.

    Every current setpoint is checked against ``max_current_A``, every sine against
    ``max_stroke_mm``, ``max_frequency_hz`` and ``max_velocity_m_s`` (2 pi f X), and, with a
    ``force_estimate``, the estimated peak force at each test's currents against
    ``max_force_N``; every displacement program over its whole history
    (:func:`program_problem`, rendered at the drive's ``program.rate_hz`` when the rig
    config's ``[actuator.program]`` is given, else at 1 kHz; with it, a waveform table longer
    than the drive's buffer is refused too). Raises :class:`LimitError`
    naming the first offending test and the limit
    (and how many tests exceed it in all); nothing is sent to any device.
    """
    w = _Walk()
    spec: TestSpec | None = None
    test_problem: str | None = None
    test_currents: list[float] = []

    def fail(msg: str) -> None:
        nonlocal test_problem
        if test_problem is None:
            test_problem = msg

    def close_test() -> None:
        nonlocal test_problem
        if spec is not None and test_problem is not None:
            w.problems.append(f"test {spec.test_id} (#{spec.index + 1} of campaign "
                              f"{campaign.name!r}): {test_problem}")
        test_problem = None

    motion: StartMotion | None = None
    settle_cycles = 0
    pause_problem: str | None = None
    for step in plan(campaign, options=options):
        if isinstance(step, BeginTest):
            close_test()
            spec = step.spec
            w.tests += 1
            test_currents = []
            motion = None
            settle_cycles = 0
        if isinstance(step, Settle):
            settle_cycles = step.max_cycles
        if isinstance(step, Record) and motion is not None:
            rec_s = (step.duration_s if step.duration_s is not None
                     else (step.cycles or 0) / motion.frequency_hz)
            test_s = settle_cycles / motion.frequency_hz + rec_s
            try:
                limits.check_duration(test_s, f"a test's rig time (at most {settle_cycles} "
                                      f"settling cycles and {rec_s:g} s recorded at "
                                      f"{motion.frequency_hz:g} Hz)", "max_test_s")
            except LimitError as err:
                fail(str(err))
        if isinstance(step, Pause) and pause_problem is None:
            try:
                limits.check_duration(step.seconds, f"a {step.reason} pause", "max_pause_s")
            except LimitError as err:
                pause_problem = f"campaign {campaign.name!r}: {err}"
        setpoint = step.current_a if isinstance(step, SetCurrent) else (
            step.step_to_a if isinstance(step, Record) else None)
        if setpoint is not None:
            a = setpoint
            try:
                limits.check_current(a)
            except LimitError as err:
                fail(str(err))
            w.current_a = a
            w.peak_current = max(w.peak_current, abs(a))
            w.min_current = min(w.min_current, a)
            test_currents.append(a)
        if isinstance(step, PlayProgram):
            problem, peaks = program_problem(step.program, limits, test_currents,
                                             force_estimate, program)
            if problem is not None:
                fail(problem)
            if peaks:
                w.max_amp = max(w.max_amp, peaks["stroke_m"])
                w.max_vel = max(w.max_vel, peaks["velocity_m_s"])
                if "force_N" in peaks:
                    w.max_force = peaks["force_N"] if w.max_force is None else max(
                        w.max_force, peaks["force_N"])
        if isinstance(step, StartMotion):
            motion = step
            w.max_amp = max(w.max_amp, step.amplitude_m)
            w.max_freq = max(w.max_freq, step.frequency_hz)
            w.max_vel = max(w.max_vel, 2 * math.pi * step.frequency_hz * step.amplitude_m)
            try:
                limits.check_sine(step.amplitude_m, step.frequency_hz)
            except LimitError as err:
                fail(str(err))
        if isinstance(step, Record) and motion is not None and force_estimate is not None:
            for a in test_currents:
                f = force_estimate(a, motion.frequency_hz, motion.amplitude_m)
                w.max_force = f if w.max_force is None else max(w.max_force, f)
                if not f <= limits.max_force_N:
                    fail(f"estimated peak force {f:.0f} N at {a:g} A, "
                         f"{motion.frequency_hz:g} Hz, {motion.amplitude_m * 1e3:g} mm exceeds "
                         f"limits.max_force_N = {limits.max_force_N:g}")
    close_test()
    if pause_problem is not None:
        w.problems.insert(0, pause_problem)
    if w.problems:
        more = (f" ({len(w.problems)} tests exceed the envelope; nothing was energised)"
                if len(w.problems) > 1 else " (nothing was energised)")
        raise LimitError(w.problems[0] + more)
    return EnvelopeSummary(w.tests, w.max_amp, w.max_freq, w.max_vel, w.peak_current,
                           w.max_force, w.min_current)


# ----------------------------------------------------------------------------- dry run


@dataclass(frozen=True)
class DryRun:
    """What a campaign would do: its steps, the envelope it needs and how long it would take.

    ``duration_s`` is rig time (wall time on the real rig): current ramps at the slew rate,
    one cycle of motion ramp-in and one of ramp-out, the settle cycles (at least), the recorded
    cycles and the pauses.
    """

    steps: tuple[Step, ...]
    envelope: EnvelopeSummary
    tests: int
    skipped: int
    duration_s: float

    def lines(self) -> list[str]:
        """The plan, one line per step, tests numbered."""
        out = []
        indent = ""
        for s in self.steps:
            if isinstance(s, BeginTest):
                indent = "    "
                out.append(s.describe())
                continue
            out.append(indent + s.describe())
            if isinstance(s, EndTest):
                indent = ""
        return out


def dry_run(campaign: Campaign, limits: Limits, *, slew_rate_a_s: float,
            force_estimate: ForceEstimate | None = None, skip: Iterable[str] = (),
            options: PlanOptions | None = None, ramp_cycles: float = 1.0) -> DryRun:
    """Check the envelope, then walk the plan without hardware and estimate its duration."""
    env = check_envelope(campaign, limits, force_estimate, options)
    skip = tuple(skip)
    steps = tuple(plan(campaign, skip=skip, options=options))
    current = 0.0
    freq = 1.0
    total = 0.0
    tests = 0
    for s in steps:
        if isinstance(s, BeginTest):
            tests += 1
        elif isinstance(s, SetCurrent):
            total += abs(s.current_a - current) / slew_rate_a_s
            current = s.current_a
        elif isinstance(s, StartMotion):
            freq = s.frequency_hz
            total += ramp_cycles / freq
        elif isinstance(s, Settle):
            total += max(s.min_cycles, 1) / freq
        elif isinstance(s, Record):
            total += (s.cycles / freq) if s.cycles is not None else float(s.duration_s or 0.0)
            if s.step_to_a is not None:
                total += abs(s.step_to_a - current) / slew_rate_a_s
                current = s.step_to_a
        elif isinstance(s, PlayProgram):
            t, _x = render(s.program, CHECK_RATE_HZ)
            total += float(t[-1])
        elif isinstance(s, StopMotion):
            total += ramp_cycles / freq
        elif isinstance(s, Pause):
            total += s.seconds
        elif isinstance(s, Finish):
            total += abs(current) / slew_rate_a_s
    n_all = len(campaign.tests())
    return DryRun(steps, env, tests, n_all - tests, total)
