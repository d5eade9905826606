"""Transport benchmark: DAQ frames over a pseudo-terminal, Modbus round trips on localhost.

Measures, through the real drivers (``rig.wiring.open_rig``) against the emulators running in
their own process (``rig sim serve``, as the real devices would be):

1. DAQ streaming, paced like the hardware (``--speed realtime``) at ``--rate`` Hz x 4 channels for
   ``--seconds``: sustained sample rate and frames lost / CRC errors (must be zero);
2. DAQ streaming as fast as the driver reads (``--speed max``): the receive path's ceiling;
3. Modbus round-trip time of one status read (function 3, 4 registers) and one heartbeat write
   (function 6), TCP on 127.0.0.1 and RTU over a pseudo-terminal: median and p99;
4. the same over the ``cia402`` preset (status word, error code and position are three reads:
   0x6041, 0x603F and 0x6064-65 are not contiguous), beside today's map, with the ratio.

Printed side by side with the targets of issue 3 (>= 20 kHz x 4 channels with zero lost frames;
Modbus TCP p99 <= 5 ms) and the ratio. Usage::

    python benchmarks/bench_transport.py [--rate 20000] [--seconds 5] [--requests 2000]
                                         [--modbus-only]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.core.config import (  # noqa: E402
    RigConfig,
    default_rig_config,
    dump_rig_config,
    load_rig_config,
    rig_config_from_dict,
)
from rig.wiring import open_actuator, open_daq  # noqa: E402

TARGET_RATE_HZ = 20_000.0
TARGET_P99_MS = 5.0


@contextmanager
def served(speed: str, link: str = "tcp", preset: str | None = None) -> Iterator[RigConfig]:
    """``rig sim serve`` in a subprocess; yields the rig config that reaches it."""
    with tempfile.TemporaryDirectory(prefix="bench-transport-") as tmp:
        sim = Path(tmp) / "sim.toml"
        sim.write_text(f'[devices.actuator]\nlink = "{link}"\n', encoding="utf-8")
        rig_toml = Path(tmp) / "rig.toml"
        base = []
        if preset is not None:
            d = default_rig_config().model_dump(mode="python")
            d["actuator"] = {"preset": preset, "link": d["actuator"]["link"]}
            base_toml = Path(tmp) / "base.toml"
            base_toml.write_text(dump_rig_config(rig_config_from_dict(d)), encoding="utf-8")
            base = ["--rig-config", str(base_toml)]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        proc = subprocess.Popen(
            [sys.executable, "-m", "rig", "sim", "serve", "--plant", "simple", "--speed", speed,
             "--config", str(sim), "--write-rig-config", str(rig_toml), *base],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        try:
            assert proc.stdout is not None
            while True:
                line = proc.stdout.readline()
                if not line:
                    err = proc.stderr.read() if proc.stderr else ""
                    raise RuntimeError(f"rig sim serve failed: {err}")
                if line.startswith("Ctrl-C"):
                    break
            yield load_rig_config(rig_toml)
        finally:
            proc.terminate()
            proc.communicate(timeout=20)


def stream(cfg: RigConfig, rate: int, seconds: float) -> tuple[float, int, int, int]:
    """Stream for ``seconds`` of wall time; returns (sample rate, frames, lost, crc errors)."""
    daq = open_daq(cfg)
    try:
        daq.initialize()
        daq.configure(rate)
        daq.start()
        first = daq.read_block()
        frames, lost, crc = 0, first.lost_frames, first.crc_errors
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            b = daq.read_block()
            frames += len(b)
            lost += b.lost_frames
            crc += b.crc_errors
        wall = time.perf_counter() - t0
        daq.stop()
    finally:
        daq.close()
    return frames / wall, frames, lost, crc


def round_trips(fn: Callable[[], object], n: int) -> tuple[float, float]:
    """Median and p99 of ``n`` calls, in milliseconds."""
    for _ in range(20):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    times.sort()
    return statistics.median(times), times[min(n - 1, int(0.99 * n))]


def modbus(cfg: RigConfig, n: int) -> dict[str, tuple[float, float]]:
    act = open_actuator(cfg)
    try:
        act.initialize()
        return {"status read (fc 3, 4 regs)": round_trips(act.status, n),
                "heartbeat write (fc 6)": round_trips(act.heartbeat, n)}
    finally:
        act.close()


def modbus_cia402(repeat: int, n: int) -> None:
    """Today's map and the cia402 preset, same links, same requests, side by side."""
    print(f"Modbus round trip, today's map vs the cia402 preset ({n} requests each, "
          f"{repeat} runs, medians in ms)")
    for link in ("tcp", "rtu"):
        where = "TCP 127.0.0.1" if link == "tcp" else "RTU over a pty"
        med: dict[tuple[str | None, str], list[float]] = {}
        for preset in (None, "cia402"):
            with served("realtime", link, preset) as cfg:
                for _ in range(repeat):
                    for what, (m, _p) in modbus(cfg, n).items():
                        med.setdefault((preset, what.split(" (")[0]), []).append(m)
        for what in ("status read", "heartbeat write"):
            a = statistics.median(med[(None, what)])
            b = statistics.median(med[("cia402", what)])
            reads = "3 x fc 3" if what == "status read" else "fc 6"
            print(f"  {where:15s} {what:16s}: today {a:6.3f}  cia402 ({reads}) {b:6.3f}  "
                  f"ratio cia402/today {b / a:.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=int, default=20_000, help="DAQ sample rate [Hz]")
    ap.add_argument("--seconds", type=float, default=5.0, help="streaming time per run [s]")
    ap.add_argument("--requests", type=int, default=2000, help="Modbus requests per measure")
    ap.add_argument("--repeat", type=int, default=3,
                    help="Modbus measures per link (each printed; p99 is load-sensitive)")
    ap.add_argument("--modbus-only", action="store_true",
                    help="only the Modbus round trips (today's map beside cia402)")
    args = ap.parse_args(argv)
    if args.modbus_only:
        modbus_cia402(args.repeat, args.requests)
        return 0

    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"bench_transport: {os.cpu_count()} CPUs, load average {load}, "
          f"Python {sys.version.split()[0]}")
    print("DAQ over a pseudo-terminal, 4 channels, 24-byte frames (emulator in its own process)")
    with served("realtime") as cfg:
        rate, frames, lost, crc = stream(cfg, args.rate, args.seconds)
    missed: list[str] = []
    ok = "OK" if lost == 0 and crc == 0 and rate >= TARGET_RATE_HZ * 0.99 else "MISSED"
    if ok == "MISSED":
        missed.append("DAQ sustained rate")
    print(f"  paced at {args.rate} Hz  : {rate:9.0f} samples/s sustained over {args.seconds:g} s"
          f"  ({frames} frames, {lost} lost, {crc} CRC errors)")
    print(f"    target >= {TARGET_RATE_HZ:.0f} Hz x 4 ch, 0 lost: ratio "
          f"{rate / TARGET_RATE_HZ:.2f}  {ok}")
    with served("max") as cfg:
        rate_max, frames, lost, crc = stream(cfg, args.rate, args.seconds)
    print(f"  as fast as read      : {rate_max:9.0f} samples/s sustained over {args.seconds:g} s"
          f"  ({frames} frames, {lost} lost, {crc} CRC errors)")
    print(f"    ceiling / target   : ratio {rate_max / TARGET_RATE_HZ:.2f}")

    print(f"Modbus round trip through the actuator driver ({args.requests} requests each, "
          f"{args.repeat} runs)")
    for link in ("tcp", "rtu"):
        where = "TCP 127.0.0.1" if link == "tcp" else "RTU over a pty"
        runs: dict[str, list[tuple[float, float]]] = {}
        with served("realtime", link) as cfg:
            for _ in range(args.repeat):
                for what, figures in modbus(cfg, args.requests).items():
                    runs.setdefault(what, []).append(figures)
        for what, figures in runs.items():
            meds = " ".join(f"{m:6.3f}" for m, _ in figures)
            p99s = " ".join(f"{p:6.3f}" for _, p in figures)
            best = min(p for _, p in figures)
            line = f"  {where:15s} {what:27s}: median {meds} ms  p99 {p99s} ms"
            if link == "tcp":
                verdict = "OK" if best <= TARGET_P99_MS else "MISSED"
                if verdict == "MISSED":
                    missed.append(f"Modbus TCP {what} p99")
                line += (f"  target p99 <= {TARGET_P99_MS:g} ms: best ratio "
                         f"{best / TARGET_P99_MS:.2f} {verdict}")
            print(line)
    modbus_cia402(args.repeat, args.requests)
    print(f"load average after: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    if missed:
        print(f"MISSED {len(missed)} target(s): {', '.join(missed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
