"""Fits of the real MR damper recordings in shared/data/real (third-party, see SOURCE.md)."""

from pathlib import Path

import numpy as np
import pytest

from rig.analysis.pipeline import analyse_recording
from rig.core.errors import RecordingError
from rig.recording import read_recording, read_recordings

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
pytestmark = pytest.mark.skipif(not REAL.exists(), reason="shared real data not present")
PAPER = ("bingham", "biviscous", "hysteretic_biviscous", "nvep")


def sine_files() -> list[Path]:
    return sorted(p for p in (REAL / "maurel-sine").glob("maurel_*mm_*Hz_*A*.csv")
                  if "chirp" not in p.name)


def test_maurel_sines_fit_with_nvep_and_hbv_below_bingham() -> None:
    files = sine_files()
    assert len(files) == 60
    worse = []
    for f in files:
        rec = read_recording(f)
        t = analyse_recording(rec, PAPER)
        e = {k: r.force_error for k, r in t.fits.items()}
        measured = rec.meta_float("measured_frequency_Hz")
        assert measured is not None and abs(t.frequency_hz / measured - 1) < 1e-3, f.name
        # the measured frequency runs 1.6-2 % above nominal (SOURCE.md); so must ours
        nominal = t.frequency_nominal_hz
        assert nominal is not None and 1.014 < t.frequency_hz / nominal < 1.022, f.name
        if not (e["nvep"] < e["bingham"] and e["hysteretic_biviscous"] < e["bingham"]):
            worse.append((f.name, e))
        assert e["nvep"] < 0.09 and e["hysteretic_biviscous"] < 0.11, (f.name, e)
        hb = t.fits["hysteretic_biviscous"].params
        assert hb["Cpr"] > hb["Cpo"] > 0
    assert not worse


def test_measured_amplitude_matches_the_source_notes() -> None:
    f = REAL / "maurel-sine" / "maurel_25mm_0.25Hz_0.25A_raw.csv"
    rec = read_recording(f)
    t = analyse_recording(rec, ("bingham",))
    assert t.amplitude_m * 1e3 == pytest.approx(rec.meta_float("measured_amplitude_mm"), abs=0.01)
    assert t.frequency_hz == pytest.approx(rec.meta_float("measured_frequency_Hz"), rel=5e-4)
    # the raw record has rest, ramps and a force offset: only steady whole cycles are used
    assert len(t.cycles) == 4 and t.fits["bingham"].offset_N > 20.0


def test_labcontrol_shaking_table_fits_despite_offsets() -> None:
    files = sorted((REAL / "labcontrol_utfpr_shaking_table").glob("ensaio.A.*.csv"))[:4]
    for f in files:
        t = analyse_recording(read_recording(f), PAPER)
        assert t.current_a is None and t.current_source == "unknown"
        e = {k: r.force_error for k, r in t.fits.items()}
        assert e["nvep"] < e["bingham"] and e["hysteretic_biviscous"] < e["bingham"]
        assert t.fits["nvep"].offset_N == pytest.approx(np.mean(read_recording(f).F), abs=60)


def test_non_periodic_records_are_refused_with_a_reason() -> None:
    for f in (REAL / "dyke_nees_2012_1158" / "ranran_50.csv",
              REAL / "maurel-sine" / "maurel_quake_0.20A_val.csv"):
        with pytest.raises(RecordingError, match="not a sinusoidal test") as e:
            analyse_recording(read_recording(f), ("bingham",))
        assert str(f) in str(e.value)
    assert len(read_recordings([REAL / "dyke_nees_2012_1158"])) == 2
