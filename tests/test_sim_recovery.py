"""`rig fit` on `rig sim record` output recovers the plant's NVEP parameters (issue 4).

The whole Table 1 matrix (54 tests, 5 recorded cycles each at 2 kHz, seeded sensor noise and
quantisation), no effects. Tolerances per parameter (relative, every test):
Cvi and Fc 1 %; Kve and vy 5 %; eps_y and eps_c 8 %; Cve 30 % (the preyield damping acts only
in the narrow preyield band and is the weakest parameter of the model).
"""

import subprocess
import sys
from pathlib import Path

import pytest

from rig.analysis.pipeline import analyse_recording
from rig.recording import read_recordings

ROOT = Path(__file__).resolve().parents[1]
TOL = {"Cvi": 0.01, "Fc": 0.01, "Kve": 0.05, "vy": 0.05, "eps_y": 0.08, "eps_c": 0.08,
       "Cve": 0.30}


@pytest.mark.timeout(600)
def test_nvep_parameters_recovered_across_table_1(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    r = subprocess.run(
        [sys.executable, "-m", "rig", "sim", "record", str(ROOT / "sequences/identification.toml"),
         "--effects", "none", "--seed", "11", "--out", str(out)],
        capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    recs = read_recordings([out])
    assert len(recs) == 54
    worst = dict.fromkeys(TOL, 0.0)
    for rec in recs:
        t = analyse_recording(rec, ("hysteretic_biviscous", "nvep"))
        fit = t.fits["nvep"]
        assert fit.converged and fit.force_error < 0.01, (rec.source, fit.force_error)
        for k in TOL:
            true = rec.meta_float(f"true_nvep_{k}")
            assert true is not None
            worst[k] = max(worst[k], abs(fit.params[k] / true - 1.0))
        # the frequency and amplitude are measured, not read from the metadata
        assert abs(t.frequency_hz - rec.meta_float("frequency_Hz")) < 1e-3
        assert abs(t.amplitude_m - 0.0254) < 2e-4
    for k, tol in TOL.items():
        assert worst[k] < tol, (k, worst[k])
