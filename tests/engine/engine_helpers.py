"""Shared helpers of the engine tests: a simulated rig run through the real drivers.

``run_on_sim`` starts the device emulators on the physics plant (``sim.devices.rig``), opens the
real drivers through ``rig.wiring`` (the supply's ramp sleeps through the engine's Pacer), runs
the engine into a real campaign log plus a recording sink, and returns everything a test needs
to look at afterwards: the summary, what the sink saw, the emulators' final state, the log path.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig import wiring
from rig.core.config import RigConfig, default_rig_config
from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.core.sink import BaseSink, Sink
from rig.engine import BackgroundSink, Engine, EngineOptions, Operator, Pacer, RunSummary
from rig.sinks import Fanout, LogSink
from sequences.campaign import Campaign
from sequences.sequencer import PlanOptions, check_envelope, plan
from sim.config import SimConfig
from sim.devices.rig import start_simulated_rig
from sim.physics.plant import PhysicsPlant


def campaign(**kw: Any) -> Campaign:
    """A small campaign (defaults: 0 and 1 A x 2 and 3 Hz, 2 settle, 3 recorded cycles)."""
    base: dict[str, Any] = dict(name="small", amplitude_mm=25.4, currents_A=[0.0, 1.0],
                                frequencies_Hz=[2.0, 3.0], settle_cycles=2, record_cycles=3,
                                cooling_pause_s=0.0)
    base.update(kw)
    return Campaign.model_validate(base)


def rig_config(*, watchdog_timeout_s: float = 3.0, **limits: float) -> RigConfig:
    """The embedded simulated rig with a lenient watchdog (tests run on a busy machine) and
    any limits replaced (``max_force_N=...``)."""
    base = default_rig_config()
    act = base.actuator.model_copy(update={
        "watchdog": base.actuator.watchdog.model_copy(update={"timeout_s": watchdog_timeout_s})})
    lim = base.limits.model_copy(update=limits)
    return base.model_copy(update={"actuator": act, "limits": lim})


def recalibrated(config: RigConfig, signal: str, *, gain_factor: float = 1.0,
                 offset: float = 0.0) -> RigConfig:
    """``config`` with the driver's calibration of ``signal`` changed (a mis-calibrated sensor:
    the emulator keeps the true calibration)."""
    chans = [c.model_copy(update={"gain": c.gain * gain_factor, "offset": c.offset + offset})
             if c.signal == signal else c for c in config.daq.channels]
    return config.model_copy(update={"daq": config.daq.model_copy(update={"channels": chans})})


class Recorder(BaseSink):
    """Keeps every record in order (the kind and the record), for assertions."""

    def __init__(self) -> None:
        self.items: list[tuple[str, Any]] = []
        self.closed = 0

    def on_test_start(self, spec: Any) -> None:
        self.items.append(("start", spec))

    def on_block(self, block: SampleBlock) -> None:
        self.items.append(("block", block))

    def on_cycle(self, cycle: CycleRecord) -> None:
        self.items.append(("cycle", cycle))

    def on_fit(self, fit: FitRecord) -> None:
        self.items.append(("fit", fit))

    def on_event(self, event: EventRecord) -> None:
        self.items.append(("event", event))

    def on_test_end(self, test_id: str, completed: bool) -> None:
        self.items.append(("end", (test_id, completed)))

    def close(self) -> None:
        self.closed += 1

    def kinds(self, kind: str) -> list[Any]:
        return [r for k, r in self.items if k == kind]

    def events(self, kind: str | None = None) -> list[EventRecord]:
        return [e for e in self.kinds("event") if kind is None or e.kind == kind]


@dataclass
class EmulatorState:
    """The simulated devices after the run (read from the emulators, not the drivers)."""

    supply_setpoint_a: float
    supply_output: bool
    supply_tripped: bool
    drive_enabled: bool
    drive_started: bool
    drive_running: bool
    drive_fault_code: int
    daq_streaming: bool
    plant_amplitude_cmd_m: float
    actuator_requests: int
    supply_commands: list[str]
    daq_commands: list[str]
    errors: list[BaseException] = field(default_factory=list)

    @property
    def safe(self) -> bool:
        """Coil at 0 A with the output off, drive stopped and disabled, DAQ not streaming."""
        return (self.supply_setpoint_a == 0.0 and not self.supply_output
                and not self.drive_enabled and not self.drive_started
                and not self.drive_running and not self.daq_streaming)


@dataclass
class SimRun:
    """Everything a run left behind."""

    summary: RunSummary | None
    recorder: Recorder
    state: EmulatorState
    log_path: Path
    plant: PhysicsPlant
    error: BaseException | None = None


def run_on_sim(
    tmp_path: Path,
    camp: Campaign,
    *,
    sim: SimConfig | None = None,
    config: RigConfig | None = None,
    driver_config: Callable[[RigConfig], RigConfig] | None = None,
    options: EngineOptions | None = None,
    plan_options: PlanOptions | None = None,
    extra_sinks: Sequence[Sink] = (),
    operator: Operator | None = None,
    resume: bool = False,
    log_name: str = "run.h5",
    speed: str = "max",
    check: bool = True,
) -> SimRun:
    """Run ``camp`` on a fresh simulated rig; exceptions from the engine are returned, not
    raised (``SimRun.error``), so the emulators' state can still be checked."""
    sim = sim or SimConfig()
    config = config or rig_config()
    plant = PhysicsPlant(sim.plant, seed=sim.seed)
    log_path = tmp_path / log_name
    recorder = Recorder()
    summary: RunSummary | None = None
    error: BaseException | None = None
    with start_simulated_rig(sim, plant=plant, speed=speed,  # type: ignore[arg-type]
                             rig_config=config) as rig:
        cfg = driver_config(rig.config) if driver_config is not None else rig.config
        pacer = Pacer()
        act = wiring.open_actuator(cfg)
        daq = wiring.open_daq(cfg)
        sup = wiring.open_supply(cfg, sleep=pacer.sleep)
        try:
            log = LogSink.resume(log_path) if resume else LogSink.create(log_path)
            done = log.completed
            sink = Fanout([BackgroundSink(log), recorder, *extra_sinks])
            opts = options or EngineOptions(
                heartbeat_timeout_s=cfg.actuator.watchdog.timeout_s, handle_sigint=False)
            engine = Engine(act, daq, sup, cfg.limits, sink, opts, pacer=pacer,
                            operator=operator)
            try:
                if check:
                    check_envelope(camp, cfg.limits, None, plan_options)
                summary = engine.run(plan(camp, skip=done, options=plan_options))
            except BaseException as err:
                error = err
        finally:
            act.close()
            daq.close()
            sup.close()
        # let an emulator finish what it received (nothing should be in flight)
        time.sleep(0.05)
        m = rig.actuator.model
        state = EmulatorState(
            supply_setpoint_a=rig.supply.setpoint, supply_output=rig.supply.output,
            supply_tripped=rig.supply.tripped, drive_enabled=m.enabled,
            drive_started=m.started, drive_running=m.running, drive_fault_code=m.fault_code,
            daq_streaming=rig.daq.streaming, plant_amplitude_cmd_m=m.amplitude_m,
            actuator_requests=len(rig.actuator.requests),
            supply_commands=list(rig.supply.commands), daq_commands=list(rig.daq.commands),
            errors=rig.errors(),
        )
    return SimRun(summary, recorder, state, log_path, plant, error)
