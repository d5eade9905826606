"""Study (not a method of rig diagnose): a force localised in the travel since the last reversal.

The real UTFSM loops show a plateau after every reversal (docs/physics.md, "Reversal plateau").
This script measures how much of it a force that depends on the travel ``s`` since the last
reversal carries from identification tests to held-out ones: 16 columns ``sgn(v) e^(-s/w)``
and ``sgn(v) (s/w) e^(-s/w)``, with and without the coil current, w = 0.05-0.4 mm, one set of
coefficients fitted by least squares to the baseline NVEP residuals of the identification tests
(no refit), scored on the held-out tests (mean over tests of RMS force error / peak force).

Run from the repository root (``../shared`` beside it)::

    python benchmarks/study_reversal_travel.py [--forms]

It prints, for the UTFSM raw split of docs/diagnose.md (travel from the record's history, and
from the sine's phase), for effect-free simulated campaigns with three damper models (seed
1201, 5 recorded cycles) and for the foreign null and backlash campaigns: the error before and
after, identification and held out. Exit status 0; it checks no target.

``--forms``: on the UTFSM raw split only, the library's profile (``rig.analysis.reversal``: hats
at its knots, with and without the current) beside other forms of it, the same least-squares
surrogate (which reproduces the diagnosis' held-out 2.81 % to 0.01 point): a part growing with
the speed (instantaneous, or the test's peak), a profile per test session (the 200 Hz and the
1 kHz DAQ settings), a profile over the time since the reversal instead of the travel, one over
the travel in units of the test's amplitude, and a part the same in both directions.
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "diagnose"))

import dg_scenarios as S  # noqa: E402

import rig.diagnose.model as M  # noqa: E402
from rig.analysis import reversal  # noqa: E402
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


FormColumns = Callable[[Case, np.ndarray, np.ndarray], list[np.ndarray]]
V_REF = 0.126  # m/s: the split's highest peak speed (5 mm at 4 Hz)

#: name -> extra columns of a test beside the library's (hats H in the direction of motion
#: times 1 and I; arguments: the test, H, the unsigned hats)
FORMS: dict[str, FormColumns | None] = {
    "library (knots 0-0.8 mm, x 1 and x I)": None,
    "+ x I |v| / v_ref": lambda c, H, H0: [H * (c.current_a or 0.0)
                                           * (np.abs(c.v) / V_REF)[:, None]],
    "+ x I v_peak / v_ref (the test's)": lambda c, H, H0: [H * (c.current_a or 0.0)
                                                          * c.vmax / V_REF],
    "+ the same in both directions (x 1, x I)": lambda c, H, H0: [H0, H0 * (c.current_a or 0.0)],
}


def form_block(c: Case, extra: FormColumns | None, over: str = "travel") -> Block:
    """The baseline residual of one test and a profile form's columns."""
    base = M.evaluate(c, {}, c.q0)
    s = c.reversal_travel()[0]
    knots = reversal.KNOTS_M
    if over == "time":  # the time since the reversal on the sine [s], knots 0-32 ms
        X = max(c.amplitude_m, 1e-6)
        s = np.sqrt(2.0 * np.clip(s, 0.0, 2.0 * X) / X) / c.omega
        knots = (0.0, 2e-3, 4e-3, 8e-3, 12e-3, 16e-3, 24e-3, 32e-3)
    elif over == "amplitude":  # the travel over the test's amplitude, 5 mm the unit
        s = s * 5e-3 / max(c.amplitude_m, 1e-6)
    H0 = reversal.hats(s, knots)
    H = H0 * reversal.direction(c.v, c.vmax)[:, None]
    cols = [H, H * (c.current_a or 0.0)] + (extra(c, H, H0) if extra else [])
    return c.F - base.Fhat, np.hstack(cols), float(np.max(np.abs(c.F)))


def forms(raw: list[Case]) -> None:
    """The library's profile beside other forms of it (module docs, ``--forms``)."""
    held = [any(h in c.source for h in HELD_OUT) for c in raw]

    def split(blocks: list[Block]) -> tuple[list[Block], list[Block]]:
        return ([b for b, h in zip(blocks, held, strict=True) if not h],
                [b for b, h in zip(blocks, held, strict=True) if h])

    for label, extra in FORMS.items():
        show(label, score(*split([form_block(c, extra) for c in raw])))
    lib = [form_block(c, None) for c in raw]
    slow = [c.dt > 2e-3 for c in raw]  # the 200 Hz session
    per_session = [(r, np.hstack([C * g, C * (not g)]), sc)
                   for (r, C, sc), g in zip(lib, slow, strict=True)]
    show("one profile per session (200 Hz, 1 kHz)", score(*split(per_session)))
    for over in ("time", "amplitude"):
        show(f"over the {over} since the reversal", score(*split(
            [form_block(c, None, over) for c in raw])))


def main(argv: list[str] | None = None) -> int:
    """Print the figures of docs/physics.md."""
    if "--forms" in (sys.argv[1:] if argv is None else argv):
        forms(load_cases(sorted((SHARED / "real" / "maurel-sine").glob("*_raw.csv"))))
        return 0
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
