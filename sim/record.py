"""``rig sim record``: a campaign's tests straight from the plant, as recording CSVs.

``rig sim record CAMPAIGN.toml [--config SIM.toml] [--effects a,b] [--seed N] --out DIR``

No wire and no device emulators: one :class:`sim.physics.PhysicsPlant` runs the whole campaign
in order (so heat and remanence carry from test to test) and each test is written as
``DIR/NNN_<test_id>.csv`` in the recording format, with ``DIR/index.csv`` listing them.
``NNN`` and the ``run_index`` metadata number the tests from 1 in the order they ran, as
``rig export`` numbers a campaign log's tests (:func:`run_number`).

Each test runs as the engine would run it: the coil current is set and left to settle for
``record.current_settle_s``, the motion starts at phase zero and ramps in over
``actuator.ramp_cycles``, then ``settle_cycles`` are run, then ``record_cycles`` recorded; the
motion ramps out, the current goes to zero and the plant rests for ``cooling_pause_s``.
Only the recorded cycles are written (``t_s`` from 0 at the first recorded sample, which is at
phase zero of the command). With ``--include-settle`` the file starts at the motion start and
holds the ramp and settle cycles too; ``record_start_s`` in its metadata says where the
recorded cycles begin. For a current-step test the current switches at ``t = record_start_s``.

Metadata keys beginning with ``true_`` are the simulator's answer key (the model parameters
the damper really had over the recorded cycles, averaged; the settings of each enabled
effect); analyses of the data must not read them. An existing file is never overwritten
unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rig.core.errors import ConfigError, RecordingError
from rig.core.files import replace_atomically
from rig.recording import write_recording
from sequences.campaign import Campaign, TestSpec, load_campaign
from sim.config import SimConfig, load_sim_config
from sim.physics.config import EFFECTS, parse_effects
from sim.physics.plant import PhysicsPlant

Array = np.ndarray


@dataclass(frozen=True)
class RecordedTest:
    """One simulated test: the channels to write (SI) and the metadata."""

    spec: TestSpec
    t: Array
    x_m: Array
    F_N: Array
    I_A: Array
    T_C: Array | None
    metadata: dict[str, Any]


def run_number(spec: TestSpec) -> int:
    """The test's ``run_index``: its position in the campaign's run order, counted from 1.

    ``rig export`` numbers a log's tests the same way (the first test that ran is 1), so a
    simulated campaign and the log of the same campaign run on the rig share file names.
    """
    return spec.index + 1


def recording_filename(spec: TestSpec) -> str:
    """The file a test is written to: ``NNN_<test_id>.csv`` (``NNN``: :func:`run_number`)."""
    return f"{run_number(spec):03d}_{spec.test_id}.csv"


def _grid(t0: float, k0: int, k1: int, fs: float) -> Array:
    return t0 + np.arange(k0, k1) / fs


def simulate_test(
    plant: PhysicsPlant, spec: TestSpec, sim: SimConfig, campaign: Campaign
) -> RecordedTest:
    """Run one test on the plant (from current settle to the end of the cooling pause)."""
    rc = sim.record
    fs = rc.sample_rate_Hz
    f = spec.frequency_hz
    start_current = spec.step_from_a if spec.step_from_a is not None else spec.current_a
    plant.set_current(start_current)
    n_cs = round(rc.current_settle_s * fs)
    if n_cs:
        plant.run(_grid(plant.t, 1, n_cs + 1, fs))
    t_motion = plant.t
    plant.set_drive(spec.amplitude_m, f, True)
    pre = (plant.config.actuator.ramp_cycles + spec.settle_cycles) / f
    t_rec = t_motion + pre
    k_pre = max(0, math.ceil(pre * fs - 1e-9) - 1)
    n_rec = max(4, round(spec.record_s * fs))
    if spec.kind == "current_step":
        b1 = plant.run(_grid(t_rec, -k_pre, 1, fs))
        tr1 = plant.trace
        plant.set_current(spec.current_a)
        b2 = plant.run(_grid(t_rec, 1, n_rec, fs))
        tr2 = plant.trace
        assert tr1 is not None and tr2 is not None
        t = np.concatenate([b1.t, b2.t])
        x = np.concatenate([b1.x_m, b2.x_m])
        F = np.concatenate([b1.F_N, b2.F_N])
        cur = np.concatenate([b1.I_A, b2.I_A])
        temp = np.concatenate([b1.T_C, b2.T_C])
        true_t = np.concatenate([tr1.T, tr2.T])
        i_mag = np.concatenate([tr1.I_mag, tr2.I_mag])
        params = {k: np.concatenate([tr1.params[k], tr2.params[k]]) for k in tr1.params}
    else:
        b = plant.run(_grid(t_rec, -k_pre, n_rec, fs))
        tr = plant.trace
        assert tr is not None
        t, x, F, cur, temp = b.t, b.x_m, b.F_N, b.I_A, b.T_C
        true_t, i_mag, params = tr.T, tr.I_mag, dict(tr.params)
    first = 0 if rc.include_settle else k_pre
    rec = slice(k_pre, None)  # the recorded cycles, for the answer key
    # stop: ramp out, coil off, cooling pause
    plant.set_drive(spec.amplitude_m, f, False)
    ramp_s = plant.config.actuator.ramp_cycles / f + 0.05
    plant.run(_grid(plant.t, 1, math.ceil(ramp_s * 1000) + 1, 1000.0))
    plant.set_current(0.0)
    plant.rest(campaign.cooling_pause_s)

    cfg = plant.config
    effects = cfg.enabled_effects()
    th = cfg.thermal_drift
    temp_recorded = not (th.enabled and not th.record_temperature)
    t0 = t_motion if rc.include_settle else t_rec
    meta: dict[str, Any] = {
        "test_id": spec.test_id,
        "kind": spec.kind,
        "run_index": run_number(spec),
        "campaign": campaign.name,
        "frequency_Hz": f,
        "current_A": spec.current_a,
        "amplitude_mm": spec.amplitude_m * 1e3,
        "settle_cycles": spec.settle_cycles,
        "record_cycles": spec.record_cycles,
        "sample_rate_Hz": fs,
        "record_start_s": float(t_rec - t0),
        "temperature_C": float(np.mean(temp[rec])) if temp_recorded else math.nan,
        "campaign_time_s": float(t_rec),
        "source": "rig sim record",
        "seed": plant.seed,
        "effects": ",".join(effects) if effects else "none",
        "model": cfg.damper.model,
    }
    if spec.step_from_a is not None:
        meta["step_from_A"] = spec.step_from_a
    meta["true_model"] = cfg.damper.model
    for name, arr in params.items():
        meta[f"true_{cfg.damper.model}_{name}"] = float(np.mean(arr[rec]))
    meta["true_temperature_C"] = float(np.mean(true_t[rec]))
    meta["true_field_current_A"] = float(np.mean(i_mag[rec]))
    for e in effects:
        for key, val in getattr(cfg, e).model_dump().items():
            if key != "enabled" and val is not None:
                meta[f"true_{e}_{key}"] = val
    return RecordedTest(
        spec=spec, t=t[first:] - t0, x_m=x[first:], F_N=F[first:], I_A=cur[first:],
        T_C=temp[first:] if temp_recorded else None, metadata=meta,
    )


def record_campaign(
    campaign: Campaign,
    sim: SimConfig,
    out_dir: str | Path,
    overwrite: bool = False,
    progress: Callable[[RecordedTest], None] | None = None,
) -> list[Path]:
    """Simulate every test of ``campaign`` in order and write it to ``out_dir``.

    Every target file is checked before anything is simulated: an existing one is an error
    (naming it) unless ``overwrite``.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise RecordingError(str(out), "exists and is not a folder")
    tests = campaign.tests()
    targets = [out / recording_filename(s) for s in tests]
    index = out / "index.csv"
    if not overwrite:
        for p in [*targets, index]:
            if p.exists():
                raise RecordingError(
                    str(p), "already exists (refusing to overwrite; pass --overwrite to replace)"
                )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RecordingError(str(out), f"cannot create the folder ({err})") from err
    plant = PhysicsPlant(sim.plant, seed=sim.seed)
    rows = ["run_index,test_id,kind,current_A,frequency_Hz,file"]

    def write(rt: RecordedTest, path: Path) -> None:
        channels = {"x_mm": rt.x_m * 1e3, "F_N": rt.F_N, "I_A": rt.I_A}
        if rt.T_C is not None:
            channels["T_C"] = rt.T_C
        write_recording(path, rt.t, channels, rt.metadata, overwrite=overwrite)

    # one writer thread formats test k while the compiled loop (which releases the GIL)
    # simulates test k + 1; at most one file is in flight, and its error surfaces here
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="sim-record-writer") as pool:
        pending: Future[None] | None = None
        for spec, path in zip(tests, targets, strict=True):
            rt = simulate_test(plant, spec, sim, campaign)
            if pending is not None:
                pending.result()
            pending = pool.submit(write, rt, path)
            rows.append(f"{run_number(spec)},{spec.test_id},{spec.kind},{spec.current_a!r},"
                        f"{spec.frequency_hz!r},{path.name}")
            if progress is not None:
                progress(rt)
        if pending is not None:
            pending.result()
    text = "\n".join(rows) + "\n"
    replace_atomically(index, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return targets


def build_sim_config(
    config_path: str | None, effects: str | None, seed: int | None, rate: float | None = None,
    include_settle: bool = False,
) -> SimConfig:
    """The sim config of the command line: file (or defaults), then the options over it."""
    sim = load_sim_config(config_path) if config_path else SimConfig()
    update: dict[str, Any] = {}
    if effects is not None:
        try:
            names = parse_effects(effects)
        except ValueError as err:
            raise ConfigError(f"--effects: {err}") from None
        update["plant"] = sim.plant.with_effects(names)
    if seed is not None:
        if seed < 0:
            raise ConfigError(f"--seed: expected a non-negative integer, got {seed}")
        update["seed"] = seed
    rec: dict[str, Any] = {}
    if rate is not None:
        if not (math.isfinite(rate) and 0 < rate <= 1e6):
            raise ConfigError(f"--rate: expected a sample rate in (0, 1e6] Hz, got {rate}")
        rec["sample_rate_Hz"] = rate
    if include_settle:
        rec["include_settle"] = True
    if rec:
        update["record"] = sim.record.model_copy(update=rec)
    return sim.model_copy(update=update)


def _main(args: argparse.Namespace) -> int:
    campaign = load_campaign(args.campaign)
    sim = build_sim_config(args.config, args.effects, args.seed, args.rate, args.include_settle)
    t0 = time.perf_counter()
    paths = record_campaign(campaign, sim, args.out, overwrite=args.overwrite)
    effects = sim.plant.enabled_effects()
    print(f"wrote {len(paths)} recordings to {args.out} (model {sim.plant.damper.model}, "
          f"effects {','.join(effects) if effects else 'none'}, seed {sim.seed}) "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


def register(simsub: Any) -> None:
    """Add ``rig sim record``."""
    p: argparse.ArgumentParser = simsub.add_parser(
        "record", help="simulate a campaign straight from the plant into recording CSVs",
        description="Simulate a campaign straight from the physics plant (no wire, no device "
        "emulators) and write each test as DIR/NNN_<test_id>.csv in the recording format, "
        "numbered from 1 in run order, with DIR/index.csv listing them. Metadata keys "
        "beginning with true_ are the simulator's answer key.",
    )
    p.add_argument("campaign", metavar="CAMPAIGN.toml", help="campaign file")
    p.add_argument("--config", metavar="SIM.toml", help="sim config (default: built-in plant)")
    p.add_argument("--effects", metavar="LIST",
                   help=f"effects to switch on, replacing the config's choice: 'none', 'all' or "
                        f"a comma-separated list of {', '.join(EFFECTS)}")
    p.add_argument("--seed", type=int, help="noise seed (default: the config's seed)")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="sample rate (default: record.sample_rate_Hz, 2000)")
    p.add_argument("--include-settle", action="store_true",
                   help="also write the ramp and settle cycles before the recorded ones")
    p.add_argument("--overwrite", "--force", action="store_true", dest="overwrite",
                   help="replace existing recordings (--force: the same, as in the other commands)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_main)

