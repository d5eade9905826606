"""The recording CSV loader: units, metadata, folder order, and clear errors for bad files."""

import math
from pathlib import Path

import numpy as np
import pytest

from rig.core.errors import RecordingError
from rig.recording import read_recording, read_recordings, write_recording

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_units_are_converted_to_si_and_extras_kept(tmp_path: Path) -> None:
    p = write(tmp_path, "a.csv",
              "# frequency_Hz = 2.0\n# current_A = 0.4\n# operator = Ana\n"
              "t_s,x_in,F_lbf,V_V,T_C\n0,1,1,5,20\n0.001,2,-2,5,21\n0.002,0,0,5,21\n"
              "0.003,-1,1,5,22\n")
    r = read_recording(p)
    np.testing.assert_allclose(r.x, [0.0254, 0.0508, 0, -0.0254])
    np.testing.assert_allclose(r.F, np.array([1, -2, 0, 1]) * 4.4482216152605)
    assert r.metadata == {"frequency_Hz": 2.0, "current_A": 0.4, "operator": "Ana"}
    assert list(r.extra) == ["V_V"] and r.T is not None and r.I is None
    assert r.meta_float("current_A") == 0.4 and r.meta_float("operator") is None


@pytest.mark.parametrize(
    "header,rows,message",
    [
        ("t_s,x_furlong,F_N", "0,1,1", "unknown unit 'furlong'"),
        ("t_s,x_mm", "0,1", "missing column 'F_N, F_kN or F_lbf'"),
        ("t_s,x_mm,F_N", "0,1,nan\n0.1,1,2\n0.2,1,2\n0.3,1,2", "non-finite values"),
        ("t_s,x_mm,F_N", "0,1,1\n0,1,1\n0.2,1,2\n0.3,1,1", "strictly increasing"),
        ("t_s,x_mm,F_N", "0,1,abc", "malformed numbers"),
        ("t_s,x_mm,F_N", "0,1", "rows have 2 values"),
    ],
)
def test_bad_files_name_the_file_and_the_problem(
    tmp_path: Path, header: str, rows: str, message: str
) -> None:
    p = write(tmp_path, "bad.csv", f"# k = v\n{header}\n{rows}\n")
    with pytest.raises(RecordingError) as e:
        read_recording(p)
    assert str(p) in str(e.value) and message in str(e.value)


def test_folder_is_read_in_run_index_order_and_skips_non_recordings(tmp_path: Path) -> None:
    body = "t_s,x_m,F_N\n0,0,0\n1,1,1\n2,0,0\n3,1,1\n"
    write(tmp_path, "a.csv", "# run_index = 3\n" + body)
    write(tmp_path, "b.csv", "# run_index = 1\n" + body)
    write(tmp_path, "c.csv", "# run_index = 2\n" + body)
    write(tmp_path, "index.csv", "file,notes\na.csv,x\n")
    names = [Path(r.source).name for r in read_recordings([tmp_path])]
    assert names == ["b.csv", "c.csv", "a.csv"]


def test_write_is_atomic_and_refuses_to_overwrite(tmp_path: Path) -> None:
    t = np.arange(5) * 0.01
    p = write_recording(tmp_path / "r.csv", t, {"x_m": t * 2, "F_N": t * 3},
                        {"frequency_Hz": 1.5})
    r = read_recording(p)
    np.testing.assert_allclose(r.F, t * 3)
    assert r.meta_float("frequency_Hz") == 1.5
    with pytest.raises(RecordingError, match="refusing to overwrite"):
        write_recording(p, t, {"x_m": t, "F_N": t})
    assert read_recording(p).meta_float("frequency_Hz") == 1.5
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.skipif(not REAL.exists(), reason="shared real data not present")
def test_every_real_file_loads() -> None:
    recs = read_recordings(sorted(p for p in REAL.iterdir() if p.is_dir()))
    assert len(recs) == 68 + 82 + 2
    for r in recs:
        assert len(r.t) > 100 and np.all(np.isfinite(r.F))
    dyke = next(r for r in recs if "ranran" in r.source)
    assert dyke.v is not None and math.isclose(dyke.sample_rate_hz, 3004.8, rel_tol=1e-4)
