"""Benchmark: ``rig run`` of the paper's Table 1 + Table 2 campaigns on the simulated rig.

    python benchmarks/bench_campaign.py [--fitter process|thread] [--realtime-cycles 60]
                                        [--skip-max] [--skip-realtime]

1. Max speed: ``sequences/identification.toml`` (54 tests) then ``sequences/validation.toml``
   (48 tests), 5 recorded cycles each, 3 settle cycles (at least; until steady), 10 s cooling
   pauses, back to back on one simulated rig (the physics plant: servo actuator, sensor noise)
   over the real drivers (Modbus TCP to the drive emulator, the DAQ and the supply on
   pseudo-terminals), with everything ``rig run`` does: interlocks, on-line fits of the four
   paper models in the worker, the crash-safe log (journal fdatasync'd per cycle) in its own
   thread, the plain-text view. Printed: wall and CPU time for the 102 tests against the
   120 s target, and the on-line fit latency (median, p99).
2. Real time: one test at 1.0 A and 3 Hz (``--realtime-cycles`` recorded cycles) with the
   simulated rig paced to the wall clock. Printed: the fit latency (median, p99, max) and the
   p99 as a fraction of the 333 ms cycle period, against the 10 % target.

The fit latency is measured from the moment the cycle's last sample has been read from the
DAQ to the moment its fit result is ready (queueing in the worker included). CPU time is the
process's user+system time (the machine may be shared with other work: look at both).
"""

from __future__ import annotations

import argparse
import io
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rig import wiring
from rig.core.config import default_rig_config
from rig.engine import BackgroundSink, Engine, EngineOptions, Pacer, RunSummary
from rig.live import PlainLog
from rig.sinks import Fanout, LogSink
from sequences.campaign import Campaign, load_campaign
from sequences.sequencer import check_envelope, model_peak_force, plan
from sim.config import SimConfig
from sim.devices.rig import SimulatedRig, start_simulated_rig
from sim.physics.plant import PhysicsPlant

ROOT = Path(__file__).resolve().parents[1]
TARGET_WALL_S = 120.0
TARGET_RT_FRACTION = 0.10


def run(sim: SimulatedRig, campaign: Campaign, log: Path, fitter: str) -> RunSummary:
    cfg = sim.config
    plant = sim.plant
    assert isinstance(plant, PhysicsPlant)
    check_envelope(campaign, cfg.limits, model_peak_force(plant.model, plant.damper_params))
    pacer = Pacer()
    act = wiring.open_actuator(cfg)
    daq = wiring.open_daq(cfg)
    sup = wiring.open_supply(cfg, sleep=pacer.sleep)
    try:
        view = PlainLog(len(campaign.tests()), stream=io.StringIO())
        sink = Fanout([BackgroundSink(LogSink.create(log)), view])
        opts = EngineOptions(fitter=fitter,  # type: ignore[arg-type]
                             heartbeat_timeout_s=cfg.actuator.watchdog.timeout_s)
        return Engine(act, daq, sup, cfg.limits, sink, opts, pacer=pacer).run(plan(campaign))
    finally:
        act.close()
        daq.close()
        sup.close()


def cpu() -> float:
    t = os.times()
    return t.user + t.system


def pct(a: list[float], q: float) -> float:
    return float(np.percentile(a, q)) if a else math.nan


def bench_max(fitter: str) -> bool:
    campaigns = [load_campaign(ROOT / "sequences" / f"{n}.toml")
                 for n in ("identification", "validation")]
    sim_config = SimConfig()
    plant = PhysicsPlant(sim_config.plant, seed=sim_config.seed)
    with tempfile.TemporaryDirectory() as d:
        c0, t0 = cpu(), time.perf_counter()
        summaries = []
        with start_simulated_rig(sim_config, plant=plant, speed="max",
                                 rig_config=default_rig_config()) as sim:
            for camp in campaigns:
                s = run(sim, camp, Path(d) / f"{camp.name}.h5", fitter)
                if s.outcome != "completed":
                    raise SystemExit(f"{camp.name}: {s.outcome}: {s.reason}")
                summaries.append(s)
        wall, cpu_s = time.perf_counter() - t0, cpu() - c0
        size = sum(p.stat().st_size for p in Path(d).iterdir())
    tests = sum(len(s.completed) for s in summaries)
    cycles = sum(s.cycles for s in summaries)
    lat = [x for s in summaries for x in s.fit_latencies_s]
    comp = [x for s in summaries for x in s.fit_compute_s]
    samples = sum(s.samples for s in summaries)
    virtual = sum(len(c.tests()) for c in campaigns)
    print(f"max speed, Table 1 + Table 2 ({virtual} tests, 5 recorded cycles each), "
          f"fitter={fitter}")
    print(f"  tests complete        {tests}  cycles {cycles}  fits {len(lat)}  "
          f"samples {samples}  log+journal {size / 1e6:.0f} MB")
    print(f"  wall time             {wall:7.1f} s   target {TARGET_WALL_S:.0f} s   "
          f"ratio {wall / TARGET_WALL_S:.2f}   (CPU {cpu_s:.1f} s)"
          f"   {'OK' if wall <= TARGET_WALL_S else 'MISSED'}")
    print(f"  fit latency           median {pct(lat, 50) * 1e3:6.1f} ms   "
          f"p99 {pct(lat, 99) * 1e3:6.1f} ms   max {max(lat) * 1e3:6.1f} ms")
    print(f"  fit compute           median {pct(comp, 50) * 1e3:6.1f} ms   "
          f"p99 {pct(comp, 99) * 1e3:6.1f} ms")
    return wall <= TARGET_WALL_S


def bench_realtime(fitter: str, cycles: int) -> bool:
    camp = Campaign(name="realtime", amplitude_mm=25.4, currents_A=[1.0], frequencies_Hz=[3.0],
                    settle_cycles=3, record_cycles=cycles)
    sim_config = SimConfig()
    plant = PhysicsPlant(sim_config.plant, seed=sim_config.seed)
    with tempfile.TemporaryDirectory() as d:
        c0, t0 = cpu(), time.perf_counter()
        with start_simulated_rig(sim_config, plant=plant, speed="realtime",
                                 rig_config=default_rig_config()) as sim:
            s = run(sim, camp, Path(d) / "rt.h5", fitter)
        wall, cpu_s = time.perf_counter() - t0, cpu() - c0
    if s.outcome != "completed":
        raise SystemExit(f"realtime: {s.outcome}: {s.reason}")
    lat = s.fit_latencies_s
    period = 1.0 / 3.0
    p99 = pct(lat, 99)
    print(f"real time, 1.0 A at 3 Hz, {len(lat)} recorded cycles, fitter={fitter}")
    print(f"  wall time             {wall:7.1f} s   (CPU {cpu_s:.1f} s, "
          f"{100 * cpu_s / wall:.0f} % of one core)")
    print(f"  fit latency           median {pct(lat, 50) * 1e3:6.1f} ms   p99 {p99 * 1e3:6.1f} ms"
          f"   max {max(lat) * 1e3:6.1f} ms")
    print(f"  p99 / period          {p99 / period:7.3f}     target {TARGET_RT_FRACTION:.2f}   "
          f"ratio {p99 / period / TARGET_RT_FRACTION:.2f}"
          f"   {'OK' if p99 / period <= TARGET_RT_FRACTION else 'MISSED'}")
    print(f"  fit compute           median {pct(s.fit_compute_s, 50) * 1e3:6.1f} ms   "
          f"p99 {pct(s.fit_compute_s, 99) * 1e3:6.1f} ms")
    return p99 / period <= TARGET_RT_FRACTION


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fitter", choices=("thread", "process"), default="process")
    ap.add_argument("--realtime-cycles", type=int, default=60)
    ap.add_argument("--skip-max", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    ok = True
    if not args.skip_max:
        ok = bench_max(args.fitter) and ok
    if not args.skip_realtime:
        ok = bench_realtime(args.fitter, args.realtime_cycles) and ok
    if not ok:
        print("MISSED a target (see above)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
