"""Study (not a method of rig diagnose): a force localised in the travel since the last reversal.

The real UTFSM loops show a plateau after every reversal (docs/physics.md, "Reversal plateau").
This script measures how much of it a force that depends on the travel ``s`` since the last
reversal carries from identification tests to held-out ones: 16 columns ``sgn(v) e^(-s/w)``
and ``sgn(v) (s/w) e^(-s/w)``, with and without the coil current, w = 0.05-0.4 mm, one set of
coefficients fitted by least squares to the baseline NVEP residuals of the identification tests
(no refit), scored on the held-out tests (mean over tests of RMS force error / peak force).

Run from the repository root (``../shared`` beside it)::

    python benchmarks/study_reversal_travel.py

It prints, for the UTFSM raw split of docs/diagnose.md (travel from the record's history, and
from the sine's phase), for effect-free simulated campaigns with three damper models (seed
1201, 5 recorded cycles) and for the foreign null and backlash campaigns: the error before and
after, identification and held out. Exit status 0; it checks no target.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "diagnose"))

import dg_scenarios as S  # noqa: E402

import rig.diagnose.model as M  # noqa: E402
from rig.diagnose.cases import Case, load_cases  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.physics.config import PlantConfig  # noqa: E402
from sim.record import record_campaign  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
WIDTHS_M = (0.05e-3, 0.1e-3, 0.2e-3, 0.4e-3)
HELD_OUT = ("_2mm_5.00Hz_", "_5mm_4.00Hz_")

Block = tuple[np.ndarray, np.ndarray, float]  # residual, columns, peak force


def travel_since_reversal(x: np.ndarray) -> np.ndarray:
    """Distance travelled since the last change of direction (periodic record, two passes)."""
    s = np.zeros(len(x))
    x_rev, d = x[0], 0.0
    for _ in range(2):
        for i in range(1, len(x)):
            dx = x[i] - x[i - 1]
            if dx != 0.0:
                sg = 1.0 if dx > 0 else -1.0
                if sg != d:
                    x_rev, d = x[i - 1], sg
            s[i] = abs(x[i] - x_rev)
    s[0] = s[-1]
    return s


def block(c: Case, from_phase: bool = False) -> Block:
    """The baseline residual of one test and its reversal-travel columns."""
    base = M.evaluate(c, {}, c.q0)
    sg = np.tanh(c.v / (0.05 * np.max(np.abs(c.v))))
    if from_phase:
        X = max(c.amplitude_m, 1e-6)
        s = np.maximum(X * (1.0 + sg * c.x / X), 0.0)
    else:
        s = travel_since_reversal(c.x)
    current = c.current_a or 0.0
    cols = []
    for w in WIDTHS_M:
        e = np.exp(-s / w)
        for f in (e, (s / w) * e):
            cols += [sg * f, sg * f * current]
    return c.F - base.Fhat, np.array(cols).T, float(np.max(np.abs(c.F)))


def score(ident: list[Block], held: list[Block]) -> tuple[float, float, float, float]:
    """Mean force error [%] before and after, on the identification and held-out tests."""
    A = np.vstack([C / sc for _r, C, sc in ident])
    y = np.concatenate([r / sc for r, _C, sc in ident])
    coef = np.linalg.lstsq(A, y, rcond=None)[0]

    def err(bl: list[Block], cf: np.ndarray) -> float:
        return 100 * float(np.mean([np.sqrt(np.mean((r - C @ cf) ** 2)) / sc
                                    for r, C, sc in bl]))

    zero = np.zeros(A.shape[1])
    return err(ident, zero), err(ident, coef), err(held, zero), err(held, coef)


def show(label: str, fig: tuple[float, float, float, float]) -> None:
    """One line of figures."""
    print(f"{label:44s} identification {fig[0]:5.2f} -> {fig[1]:5.2f} %   "
          f"held out {fig[2]:5.2f} -> {fig[3]:5.2f} %", flush=True)


def main() -> int:
    """Print the figures of docs/physics.md."""
    raw = load_cases(sorted((SHARED / "real" / "maurel-sine").glob("*_raw.csv")))
    for phase in (False, True):
        bl = [(block(c, phase), any(h in c.source for h in HELD_OUT)) for c in raw]
        show("UTFSM raw 20 + 10, travel from the " + ("phase" if phase else "history"),
             score([b for b, h in bl if not h], [b for b, h in bl if h]))
    with tempfile.TemporaryDirectory(prefix="rig-study-") as tmp:
        sc = S.Scenario({}, 1201, record_cycles=5)
        for model in ("bouc_wen", "hysteretic_biviscous", "nvep"):
            sets = []
            for val in (False, True):
                out = Path(tmp) / f"{model}-{val}"
                cfg = SimConfig(seed=1201 + (1000 if val else 0),
                                record={"sample_rate_Hz": 1000.0},
                                plant=PlantConfig.model_validate({"damper": {"model": model}}))
                record_campaign(S.campaign(sc, val), cfg, out)
                sets.append([block(c) for c in load_cases([out])])
            show(f"simulated, no effect, {model} damper", score(sets[0], sets[1]))
    for name in ("null", "backlash"):
        d = SHARED / "foreign" / name
        show(f"foreign {name}", score([block(c) for c in load_cases([d / "identification"])],
                                      [block(c) for c in load_cases([d / "validation"])]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
