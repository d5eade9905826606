"""``rig run CAMPAIGN.toml``: carry out a characterisation campaign on the rig.

::

    rig run CAMPAIGN.toml [--rig RIG.toml] [--sim SIM.toml] [--log LOG.h5 | --resume LOG.h5]
                          [--overwrite] [--speed realtime|max] [--plain] [--dry-run]
                          [--on-trip stop|pause] [--fitter thread|process]

Without ``--rig`` the campaign runs on the simulated rig (the embedded default rig config, the
device emulators of :mod:`sim.devices` on the physics plant of ``--sim``), through the same
drivers as the dyno; with ``--rig`` it runs on that rig, unless ``--sim`` is given too, which
simulates that rig config (its register map, calibration and limits; the links are replaced
by the emulators'). The campaign is checked against the rig's safety envelope before anything
is opened; ``--dry-run`` stops there and prints the plan and its duration.

The log defaults to ``runs/<campaign>-<YYYYmmdd-HHMMSS>.h5``; an existing log is never
overwritten without ``--overwrite``. ``--resume LOG`` continues a campaign after any
interruption (the campaign file may be left out: the log holds it), skipping completed tests.

Exit status: 0 all tests complete; 2 a user mistake (bad file, envelope exceeded, log exists);
3 the campaign stopped on a trip or a fault; 130 interrupted (Ctrl-C); 128 + N stopped by
signal N (143 SIGTERM, 129 SIGHUP, 131 SIGQUIT). Every signal that would end the process
(``rig.engine.TERMINATING_SIGNALS``) passes through the safe state first; a burst of them
changes nothing (the summary is still printed). A reader that goes away (``| head``) ends the
plain view only; the campaign and its log go on.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig.core.errors import ConfigError, InputError
from rig.core.events import EventKind

if TYPE_CHECKING:
    from rig.core.config import RigConfig
    from rig.core.records import EventRecord
    from rig.engine import Decision, ProcessFitter, RunSummary, ThreadFitter
    from sequences.campaign import Campaign
    from sequences.sequencer import ForceEstimate
    from sim.config import SimConfig

__all__ = ["default_log_path", "register", "run"]

EXIT_TRIP = 3
EXIT_INTERRUPTED = 130


def register(sub: Any) -> None:
    """Add ``rig run``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "run", help="run a campaign on the rig (the simulated rig without --rig)",
        description="Carry out a campaign's current x frequency matrix on the rig: ramp the coil "
        "current, run the sine, wait until steady, record and identify every cycle on line, "
        "with interlocks, a crash-safe HDF5 log and resume. Without --rig it runs on the "
        "simulated rig through the real drivers.",
        epilog="Output: the live view is drawn on stderr. When stderr is not a terminal "
        "(redirected to a file or a pipe) it gives way, without a warning, to plain lines on "
        "stdout, one per event, as with --plain; redirecting stdout alone (rig run ... > "
        "out.txt) keeps the live view on the terminal and sends the final summary to the "
        "file.",
    )
    p.add_argument("campaign", nargs="?", metavar="CAMPAIGN.toml",
                   help="the campaign file (may be left out with --resume)")
    p.add_argument("--rig", type=Path, metavar="RIG.toml",
                   help="the rig config (ports, register maps, calibration, limits); default: "
                        "the simulated rig")
    p.add_argument("--sim", type=Path, metavar="SIM.toml",
                   help="sim config of the simulated rig (plant, device faults); with --rig, "
                        "simulate that rig config instead of opening its ports")
    p.add_argument("--log", type=Path, metavar="LOG.h5",
                   help="the campaign log to create (default runs/<campaign>-<time>.h5)")
    p.add_argument("--resume", type=Path, metavar="LOG.h5",
                   help="continue the campaign of this log, skipping completed tests")
    p.add_argument("--overwrite", "--force", action="store_true", dest="overwrite",
                   help="replace an existing --log (--force: the same, as in the other commands)")
    p.add_argument("--keep-journal", action="store_true",
                   help="keep the log's journal (a second copy of every sample) after the "
                        "campaign completes; by default it is deleted once the HDF5 file has "
                        "been checked against it (a stopped campaign always keeps it)")
    p.add_argument("--speed", choices=("realtime", "max"), default=None,
                   help="simulated rig only: 'max' (default) runs as fast as the computer can, "
                        "'realtime' at the rig's own pace")
    p.add_argument("--plain", action="store_true",
                   help="one plain line per event on stdout instead of the live view on "
                        "stderr (headless runs; the default when stderr is not a terminal)")
    p.add_argument("--dry-run", action="store_true",
                   help="check the envelope and print the plan and its duration; touch nothing")
    p.add_argument("--on-trip", choices=("stop", "pause"), default="stop",
                   help="after a trip the rig is made safe; then stop the campaign (default) or "
                        "pause and ask whether to retry the test, skip it or stop")
    p.add_argument("--fitter", choices=("thread", "process"), default="process",
                   help="run the on-line fitter in a worker process (default: its own core, "
                        "lowest latency) or a thread (no start-up cost)")
    p.set_defaults(func=run)


def default_log_path(campaign_name: str, now: float | None = None) -> Path:
    """``runs/<campaign>-<YYYYmmdd-HHMMSS>.h5`` (a suffix is added if that exists)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in campaign_name) or "campaign"
    base = Path("runs") / f"{safe}-{stamp}"
    path = base.with_suffix(".h5")
    k = 2
    while path.exists() or Path(str(path) + ".journal").exists():
        path = Path(f"{base}-{k}.h5")
        k += 1
    return path


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot be read ({err})") from err


def _campaign_from_log(log: Path) -> tuple[Campaign, str]:
    from rig.log import open_log
    from sequences.campaign import Campaign, parse_toml_model

    with open_log(log) as r:
        text = r.config.campaign_config
    if not text.strip():
        raise ConfigError(f"{log}: holds no campaign; name the campaign file")
    return parse_toml_model(f"{log} (its campaign)", text, Campaign), text


def _same_campaign(a: Campaign, b: Campaign, log: Path, source: str) -> None:
    da, db = a.model_dump(), b.model_dump()
    for key in da:
        if da[key] != db.get(key):
            raise ConfigError(
                f"{source}: field '{key}' differs from the campaign in {log} "
                f"({da[key]!r} here, {db.get(key)!r} in the log); resume with the campaign the "
                "log was started with (or leave the campaign file out)")


def _sim_force_estimate(sim_config: SimConfig) -> ForceEstimate:
    """Peak force from the simulated damper's own parameter laws (its model over a cycle)."""
    from sequences.sequencer import model_peak_force
    from sim.physics.plant import PhysicsPlant

    plant = PhysicsPlant(sim_config.plant, seed=sim_config.seed)
    return model_peak_force(plant.model, plant.damper_params)


def _stdin_operator(event: EventRecord) -> Decision:
    print(f"\nrig: {event.kind}: {event.message}\nrig: the rig is in its safe state. "
          "[r]etry the test, [s]kip it, or [q]uit? ", end="", file=sys.stderr, flush=True)
    line = sys.stdin.readline()
    answer = line.strip().lower()[:1]
    if answer == "r":
        return "retry"
    if answer == "s":
        return "skip"
    return "stop"


def run(args: argparse.Namespace) -> int:
    """Run the campaign; returns the exit status."""
    from rig.core.config import default_rig_config, dump_rig_config, load_rig_config
    from sequences.campaign import load_campaign
    from sequences.sequencer import check_envelope, dry_run

    if args.log is not None and args.resume is not None:
        raise InputError("--log and --resume: give one (--resume continues an existing log)")
    simulated = args.rig is None or args.sim is not None
    if not simulated and args.speed is not None:
        raise InputError("--speed applies to the simulated rig only (no --rig, or with --sim)")
    if args.campaign is None and args.resume is None:
        raise InputError("rig run: name a campaign file (or --resume LOG.h5)")
    if args.resume is not None:
        from rig.log import journal_path

        if not (args.resume.exists() or journal_path(args.resume).exists()):
            raise InputError(f"{args.resume}: no such campaign log to resume")

    # -- configuration (nothing opened yet)
    if args.campaign is not None:
        campaign_path = Path(args.campaign)
        campaign_text = _read_text(campaign_path, "campaign")
        campaign = load_campaign(campaign_path)
    if args.resume is not None:
        logged, logged_text = _campaign_from_log(args.resume)
        if args.campaign is None:
            campaign, campaign_text = logged, logged_text
        else:
            _same_campaign(campaign, logged, args.resume, str(args.campaign))
    if args.rig is not None:
        rig_config = load_rig_config(args.rig)
        rig_text = _read_text(args.rig, "rig config")
    else:
        rig_config = default_rig_config()
        rig_text = dump_rig_config(rig_config)
    sim_config = None
    if simulated:
        from sim.config import SimConfig, load_sim_config

        sim_config = load_sim_config(args.sim) if args.sim is not None else SimConfig()
    force_estimate = _sim_force_estimate(sim_config) if sim_config is not None else None

    if args.resume is not None:
        from rig.log import journal_path, open_log

        if not journal_path(args.resume).exists():
            # a completed campaign's journal is deleted once checked: nothing is left to run
            with open_log(args.resume) as r:
                done_ids = set(r.completed_ids())
            todo = [t.test_id for t in campaign.tests() if t.test_id not in done_ids]
            if not todo:
                print(f"rig: {args.resume}: every test of campaign {campaign.name!r} is "
                      "complete; nothing to resume")
                return 0

    # -- the envelope, before anything is energised
    if campaign.programs and rig_config.actuator.program is None:
        raise InputError(f"{args.rig}: campaign {campaign.name!r} has displacement programs, "
                         "but the rig config has no [actuator.program] (how the drive plays "
                         "them: a waveform table or streamed setpoints)")
    check_envelope(campaign, rig_config.limits, force_estimate,
                   program=rig_config.actuator.program)
    if args.dry_run:
        return _dry_run(args, campaign, rig_config, force_estimate, dry_run)

    # -- the log: refuse an existing one before any device is opened
    from rig.log import journal_path

    if args.resume is not None:
        log_path = args.resume
    else:
        log_path = args.log if args.log is not None else default_log_path(campaign.name)
        from rig.core.files import check_output

        check_output(log_path.parent, "--log", folder=True)
        longest = journal_path(log_path).name  # the journal's name is the longest one
        if len(longest.encode()) > 255:
            raise InputError(f"--log {str(log_path)[:60]}...: a file name of {len(log_path.name)}"
                             " characters is too long (the journal adds 8; at most 247)")
        if not args.overwrite:
            for p in (log_path, journal_path(log_path)):
                if p.exists():
                    raise InputError(f"{p}: already exists; refusing to overwrite a campaign "
                                     "log (resume it with --resume, or pass --overwrite)")

    # -- every compiled kernel ready before any device is opened (no compile inside a test)
    fitter = _prepare(args, simulated=sim_config is not None)
    try:
        if sim_config is None:
            return _run_on(args, campaign, campaign_text, rig_config, rig_text, None, log_path,
                           force_estimate, fitter)
        from sim.devices.rig import start_simulated_rig
        from sim.physics.plant import PhysicsPlant

        plant = PhysicsPlant(sim_config.plant, seed=sim_config.seed)
        with start_simulated_rig(sim_config, plant=plant, speed=args.speed,
                                 rig_config=rig_config) as sim:
            rc = _run_on(args, campaign, campaign_text, sim.config, rig_text, sim_config,
                         log_path, force_estimate, fitter)
            problems = sim.errors()
    finally:
        fitter.close()  # the engine closed it already unless a device failed to open
    for err in problems:
        print(f"rig: warning: simulated device error: {type(err).__name__}: {err}",
              file=sys.stderr)
    return rc


#: What the first run on a fresh machine costs (numba compiling the fitter's and the plant's
#: kernels; seen here: 30 s idle, 159 s at load 7, 181-313 s at load 14-23). Later runs
#: load the cache.
FIRST_RUN_COMPILE = "about 30 s on an idle 2-core machine, minutes when it is busy"


def _prepare(args: argparse.Namespace, simulated: bool) -> ThreadFitter | ProcessFitter:
    """Start the on-line fitter and compile (or load) every numba kernel, showing progress.

    The fitter's worker compiles its kernels in its own process while this process compiles
    the simulated plant's (which the device emulators' threads would otherwise compile on
    their first sample, holding the GIL past every reply deadline).
    """
    import threading

    from rig.engine import ProcessFitter, ThreadFitter

    plain = args.plain or not sys.stderr.isatty()
    print(f"rig: preparing the fitter: compiling its kernels (first run only, "
          f"{FIRST_RUN_COMPILE}; later runs load them from the cache in seconds)",
          file=sys.stderr)
    t0 = time.perf_counter()
    plant_error: list[BaseException] = []
    plant_thread = None
    if simulated:
        def plant_warm_up() -> None:
            try:
                from sim.physics.plant import warm_up

                warm_up()
            except BaseException as err:  # re-raised below, in the main thread
                plant_error.append(err)

        plant_thread = threading.Thread(target=plant_warm_up, name="plant-warm-up",
                                        daemon=True)
        plant_thread.start()
    with _PrepareProgress(plain) as show:
        if args.fitter == "process":
            fitter: ThreadFitter | ProcessFitter = ProcessFitter(progress=show.update)
        else:
            fitter = ThreadFitter(progress=show.update)
        if plant_thread is not None:
            show.update(0, 1, "the simulated plant")
            plant_thread.join()
    if plant_error:
        fitter.close()
        raise plant_error[0]
    print(f"rig: fitter ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return fitter


class _PrepareProgress:
    """Progress of the warm-up: a rich bar on a terminal, a line per step otherwise."""

    def __init__(self, plain: bool) -> None:
        self.plain = plain
        self._t0 = time.perf_counter()
        self._progress: Any = None
        self._task: Any = None

    def __enter__(self) -> _PrepareProgress:
        if not self.plain:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._progress = Progress(TextColumn("preparing the fitter: {task.description}"),
                                      BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                      console=Console(stderr=True), transient=True)
            self._progress.start()
            self._task = self._progress.add_task("starting", total=None)
        return self

    def update(self, done: int, total: int, what: str) -> None:
        """One step begins (``done`` of ``total`` finished)."""
        if self._progress is not None:
            self._progress.update(self._task, completed=done, total=total, description=what)
        elif done < total:
            print(f"rig: preparing the fitter [{done + 1}/{total}] {what} "
                  f"({time.perf_counter() - self._t0:.0f} s)", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()


def _dry_run(args: argparse.Namespace, campaign: Campaign, rig_config: RigConfig,
             force_estimate: ForceEstimate | None, dry_run: Any) -> int:
    skip: tuple[str, ...] = ()
    if args.resume is not None:
        from rig.log import open_log

        with open_log(args.resume) as r:
            skip = r.completed_ids()
    d = dry_run(campaign, rig_config.limits, slew_rate_a_s=rig_config.supply.slew_rate_A_s,
                force_estimate=force_estimate, skip=skip)
    for line in d.lines():
        print(line)
    env = d.envelope
    lim = rig_config.limits
    where = "the simulated rig" if args.rig is None or args.sim is not None else str(args.rig)
    force = (f"estimated peak force {env.max_force_estimate_n:.0f} N "
             f"(limit {lim.max_force_N:g} N, from the simulated damper's model)"
             if env.max_force_estimate_n is not None else
             "peak force not estimated (no damper model for this rig; the force interlock "
             "stays armed)")
    print(f"dry run of campaign {campaign.name!r} on {where}: {d.tests} tests to run"
          + (f", {d.skipped} already complete" if d.skipped else "")
          + f", about {_duration(d.duration_s)} of rig time")
    print(f"envelope OK: amplitude {env.max_amplitude_m * 1e3:g} mm "
          f"(limit {lim.max_stroke_mm:g}), peak velocity {env.max_velocity_m_s:.3g} m/s "
          f"(limit {lim.max_velocity_m_s:g}), "
          f"current {_current_range(env.min_current_a, env.max_current_a)} "
          f"(limits {lim.min_current_A:g} to {lim.max_current_A:g} A), {force}")
    print("nothing was opened or energised")
    return 0


def _current_range(lo: float, peak: float) -> str:
    return f"{peak:g} A" if lo >= 0.0 else f"{lo:g} A (peak |I| {peak:g} A)"


def _duration(s: float) -> str:
    s = max(0, round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _run_on(args: argparse.Namespace, campaign: Campaign, campaign_text: str,
            config: RigConfig, rig_text: str, sim_config: SimConfig | None, log_path: Path,
            force_estimate: ForceEstimate | None,
            fitter: ThreadFitter | ProcessFitter | None = None) -> int:
    from rich.console import Console

    from rig import wiring
    from rig.core.sink import Sink
    from rig.engine import BackgroundSink, Engine, EngineOptions, Pacer
    from rig.live import LiveView, PlainLog
    from rig.sinks import Fanout, LogSink
    from sequences.sequencer import check_envelope, plan

    pacer = Pacer()
    opened: list[Any] = []
    held: dict[int, Any] = {}  # signal dispositions held while the summary is printed
    try:
        actuator = wiring.open_actuator(config)
        opened.append(actuator)
        daq = wiring.open_daq(config)
        opened.append(daq)
        supply = wiring.open_supply(config, sleep=pacer.sleep)
        opened.append(supply)

        if args.resume is not None:
            log = LogSink.resume(log_path)
            info = log.resume_info
            done = log.completed
            dropped = f", {len(info.discarded)} interrupted test(s) to re-run" \
                if info is not None and info.discarded else ""
            print(f"rig: resuming {log_path}: {len(done)} test(s) complete{dropped}",
                  file=sys.stderr)
        else:
            # the log's folder appears only now that every device has opened
            log_path.parent.mkdir(parents=True, exist_ok=True)
            meta: dict[str, Any] = {"command": " ".join(sys.argv), "on_trip": args.on_trip,
                                    "simulated": sim_config is not None}
            if sim_config is not None:
                meta["sim_config"] = sim_config.model_dump(mode="json")
                meta["speed"] = args.speed or sim_config.devices.speed
            log = LogSink.create(log_path, campaign_config=campaign_text, rig_config=rig_text,
                                 meta=meta, overwrite=args.overwrite)
            done = ()
        tests = campaign.tests()
        total = len(tests)
        print(f"rig: campaign {campaign.name!r}: {total - len(done)} of {total} tests to run on "
              f"{'the simulated rig' if sim_config is not None else config.name}; "
              f"log {log_path}", file=sys.stderr)
        view: Sink
        if args.plain or not sys.stderr.isatty():
            view = PlainLog(total, completed_tests=len(done), stream=sys.stdout)
        else:
            view = LiveView(total, completed_tests=len(done), console=Console(stderr=True),
                            title=f"rig run {campaign.name}", loops=True)
        sink = Fanout([BackgroundSink(log, name="log-writer"), view])
        options = EngineOptions(on_trip=args.on_trip, fitter=args.fitter,
                                heartbeat_timeout_s=config.actuator.watchdog.timeout_s)
        engine = Engine(actuator, daq, supply, config.limits, sink, options, pacer=pacer,
                        operator=_stdin_operator if args.on_trip == "pause" else None,
                        fitter=fitter)
        check_envelope(campaign, config.limits, force_estimate, program=config.actuator.program)
        try:
            summary = engine.run(plan(campaign, skip=done))
        except KeyboardInterrupt:  # a signal just after the engine had finished and let go
            held.update(_hold_signals())
            summary = engine.summary
    finally:
        if "summary" in locals():
            # the campaign is over and the rig safe: from here to the end of the process a late
            # signal (a burst of Ctrl-C) is only noted, so the summary is always printed
            held.update(_hold_signals())
        for dev in reversed(opened):
            dev.close()
    try:
        with contextlib.suppress(BrokenPipeError):
            _print_summary(summary, campaign, total, len(done), log_path)
            if summary.outcome == "completed" and not args.keep_journal:
                _drop_journal(log_path)
        if summary.outcome == "completed":
            return 0
        if summary.outcome == "interrupted":
            sig = summary.stop_signal
            return EXIT_INTERRUPTED if sig is None or sig == signal.SIGINT else 128 + int(sig)
        return EXIT_TRIP
    finally:
        # the caller's dispositions back (the console entry then ignores late signals while
        # the process exits; a caller in-process, a test, keeps its own)
        for sig, previous in held.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, previous)


def _drop_journal(log_path: Path) -> None:
    from rig.core.errors import LogError
    from rig.log import drop_journal, journal_path

    try:
        freed = drop_journal(log_path)
    except (LogError, OSError) as err:
        print(f"rig: journal kept: {err}", file=sys.stderr)
        return
    print(f"journal {journal_path(log_path).name} deleted ({freed / 1e6:.1f} MB; the log was "
          "checked against it; --keep-journal keeps it)")


def _hold_signals() -> dict[int, Any]:
    """The rig is already safe: a late signal must not cut the summary.

    Ignored (by the kernel) until ``rig run`` returns; the console entry (:func:`rig.cli.entry`)
    then ignores them while the process exits. Handlers that are not the default (a profiler's,
    a test timeout's) are left alone. Returns the dispositions it replaced, to put back.
    """
    from rig.engine import TERMINATING_SIGNALS

    saved: dict[int, Any] = {}
    for sig in TERMINATING_SIGNALS:
        current = signal.getsignal(sig)
        if current not in (signal.SIG_DFL, signal.default_int_handler):
            continue
        with contextlib.suppress(ValueError, OSError):  # not the main thread
            signal.signal(sig, signal.SIG_IGN)
            saved[sig] = current
    return saved


def _ms(s: float) -> str:
    return "-" if math.isnan(s) else f"{s * 1e3:.0f} ms"


#: The events the summary at the end of ``rig run`` lists.
_SUMMARY_KINDS = frozenset({
    EventKind.TRIP, EventKind.FAULT, EventKind.INTERRUPT, EventKind.ERROR,
    EventKind.SETTLE_TIMEOUT, EventKind.FIT_TIMEOUT, EventKind.FIT_FAILED, EventKind.FAULT_RESET})


def _print_summary(s: RunSummary, campaign: Campaign, total: int, skipped: int,
                   log_path: Path) -> None:
    done = skipped + len(s.completed)
    print(f"campaign {campaign.name!r}: {done}/{total} tests complete"
          + (f" ({skipped} from before)" if skipped else "")
          + f", {s.cycles} cycles recorded, {s.fits} fitted"
          + (f", {s.fit_failures} fits failed" if s.fit_failures else "")
          + f", wall time {s.wall_s:.1f} s")
    if s.fit_latencies_s:
        print(f"on-line fit latency: median {_ms(s.latency_percentile(50))}, "
              f"p99 {_ms(s.latency_percentile(99))}")
    print(f"samples {s.samples}, lost frames {s.lost_frames}, CRC errors {s.crc_errors}")
    if s.late_fits or s.frequency_fallbacks:  # one event each in the log
        print(f"on-line fits: {s.late_fits} came back after their test had ended (not kept), "
              f"{s.frequency_fallbacks} cycle(s) fitted at the nominal frequency")
    for ev in s.events:
        if ev.kind in _SUMMARY_KINDS:
            who = f" [{ev.test_id}]" if ev.test_id else ""
            print(f"event {ev.kind}{who}: {ev.message}")
    if s.safe_state_confirmed:
        print("rig left safe: actuator stopped and disabled, coil at 0 A and off, DAQ stopped")
    else:
        print("WARNING: safe state NOT confirmed: " + "; ".join(s.safe_state_errors),
              file=sys.stderr)
    if s.outcome == "completed":
        print(f"log: {log_path}  (export: rig export {log_path} --format csv --out DIR)")
    else:
        print(f"campaign {s.outcome}: {s.reason}")
        print(f"log: {log_path}  (continue with: rig run --resume {log_path})")
