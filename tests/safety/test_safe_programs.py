"""Bad displacement programs: one line, exit 2, nothing sent to the drive, nothing written.

Each case is ``rig run CAMPAIGN.toml`` as a user types it (``rig.cli.main``, real files, the
simulated rig by default): the campaign is refused while it is checked, before the simulated
rig (and so the drive) is started or a log is created. The shipped program campaigns load and
pass the envelope of the default rig.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rig.cli import main
from rig.core.config import default_rig_config, dump_rig_config
from rig.recording import write_recording
from sequences.campaign import load_campaign
from sequences.sequencer import check_envelope

pytestmark = pytest.mark.timeout(120)

SEQUENCES = Path(__file__).resolve().parents[2] / "sequences"


def one_line(capsys: pytest.CaptureFixture[str], rc: int, *words: str) -> str:
    out = capsys.readouterr()
    assert rc == 2, (out.out, out.err)
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rig: error: "), out.err
    assert "Traceback" not in out.err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _run(tmp_path: Path, campaign: str, *extra: str) -> int:
    camp = tmp_path / "camp.toml"
    camp.write_text(campaign, encoding="utf-8")
    return main(["run", str(camp), "--log", str(tmp_path / "out" / "run.h5"), *extra])


def _quake(tmp_path: Path, x_mm: np.ndarray, name: str = "quake.csv") -> Path:
    t = np.arange(len(x_mm)) / 100.0
    return write_recording(tmp_path / name, t, {"x_mm": x_mm, "F_N": np.zeros_like(t)})


@pytest.mark.parametrize("program,words", [
    ('kind = "triangle"\nvelocities_m_s = [0.1, 1.5]\nstroke_mm = 40.0\n'
     "turn_accel_m_s2 = 80.0\n",
     ["triangle1_I0.00A", "program velocity 1.5 m/s", "limits.max_velocity_m_s = 1"]),
    ('kind = "chirp"\namplitude_mm = 60.0\nf0_hz = 0.1\nf1_hz = 1.0\nduration_s = 10.0\n',
     ["chirp1_I0.00A", "exceeds limits.max_stroke_mm = 50"]),
    ('kind = "chirp"\namplitude_mm = 5.0\nf0_hz = 0.1\nf1_hz = 25.0\nduration_s = 10.0\n',
     ["chirp1_I0.00A", "program acceleration", "the actuator's 100 m/s^2"]),
    ('kind = "random"\nrms_mm = 2.0\nband_hz = 5.0\nduration_s = 30.0\nseed = 1\n',
     ["random1_I0.00A", "waveform table of 30000 points exceeds the drive's buffer of "
      "20000 points"]),
    ('kind = "triangle"\nvelocities_m_s = [1.0]\nstroke_mm = 10.0\n',
     ["camp.toml", "programs[0].triangle", "cannot reverse within the stroke"]),
])
def test_a_program_beyond_the_envelope_is_refused_before_the_rig_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], program: str, words: list[str],
) -> None:
    rc = _run(tmp_path, f'name = "p"\n[[programs]]\n{program}currents_A = [0.0]\n')
    one_line(capsys, rc, *words)
    assert not (tmp_path / "out").exists()


def test_a_program_needing_more_force_than_the_actuator_has_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    cfg = default_rig_config()
    rig = tmp_path / "rig.toml"
    rig.write_text(dump_rig_config(cfg.model_copy(update={"limits": cfg.limits.model_copy(
        update={"max_force_N": 1500.0})})), encoding="utf-8")
    camp = ('name = "p"\n[[programs]]\nkind = "triangle"\nvelocities_m_s = [0.1, 0.5]\n'
            "stroke_mm = 20.0\ncurrents_A = [0.0, 1.0]\n")
    # the simulated plant's own force estimate, with the rig config's limits
    rc = _run(tmp_path, camp, "--rig", str(rig), "--sim", str(_sim_config(tmp_path)))
    one_line(capsys, rc, "triangle1_I1.00A", "estimated peak force", "at 1 A",
             "limits.max_force_N = 1500")
    assert not (tmp_path / "out").exists()


def _sim_config(tmp_path: Path) -> Path:
    p = tmp_path / "sim.toml"
    p.write_text("seed = 1\n", encoding="utf-8")
    return p


def test_a_record_with_no_motion_and_a_bad_file_are_refused_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    still = _quake(tmp_path, np.full(500, 1.5), "still.csv")
    rc = _run(tmp_path, f'name = "p"\n[[programs]]\nkind = "file"\npath = "{still}"\n'
                        "currents_A = [0.0]\n")
    one_line(capsys, rc, "camp.toml", "programs[0].file", f"program file {still}",
             "does not move", "a record with no motion")
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_mm\n0,1\n1,2\nnot,a number\n", encoding="utf-8")
    rc = _run(tmp_path, 'name = "p"\n[[programs]]\nkind = "file"\npath = "bad.csv"\n'
                        "currents_A = [0.0]\n")
    one_line(capsys, rc, "camp.toml", "programs[0].file", "program file", "bad.csv")
    rc = _run(tmp_path, 'name = "p"\n[[programs]]\nkind = "file"\npath = "none.csv"\n'
                        "currents_A = [0.0]\n")
    one_line(capsys, rc, "camp.toml", "none.csv", "no such file")
    assert not (tmp_path / "out").exists()


def test_a_campaign_without_tests_and_a_duplicate_current_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    rc = _run(tmp_path, 'name = "p"\n')
    one_line(capsys, rc, "camp.toml", "field 'currents_A': required field is missing")
    rc = _run(tmp_path, 'name = "p"\n[[programs]]\nkind = "chirp"\namplitude_mm = 2.0\n'
                        "f0_hz = 1.0\nf1_hz = 5.0\nduration_s = 4.0\ncurrents_A = [0.5, 0.5]\n")
    one_line(capsys, rc, "camp.toml", "programs[0].chirp.currents_A", "duplicate value 0.5 A")


@pytest.mark.parametrize("name,tests", [("force_velocity.toml", 5),
                                        ("validation_programs.toml", 6)])
def test_the_shipped_program_campaigns_load_and_fit_the_default_envelope(
    name: str, tests: int,
) -> None:
    camp = load_campaign(SEQUENCES / name)
    cfg = default_rig_config()
    env = check_envelope(camp, cfg.limits, None, program=cfg.actuator.program)
    assert env.tests == tests and all(t.kind == "program" for t in camp.tests())
    if name == "force_velocity.toml":
        assert env.max_velocity_m_s == pytest.approx(0.5, rel=1e-6)
        assert {t.current_a for t in camp.tests()} == {0.0, 0.25, 0.5, 0.75, 1.0}


def test_a_rig_config_without_a_program_section_refuses_a_program_campaign(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    cfg = default_rig_config()
    rig = tmp_path / "rig.toml"
    rig.write_text(dump_rig_config(cfg.model_copy(update={"actuator": cfg.actuator.model_copy(
        update={"program": None})})), encoding="utf-8")
    rc = _run(tmp_path, 'name = "p"\n[[programs]]\nkind = "chirp"\namplitude_mm = 2.0\n'
                        "f0_hz = 1.0\nf1_hz = 5.0\nduration_s = 4.0\ncurrents_A = [0.5]\n",
              "--rig", str(rig), "--sim", str(_sim_config(tmp_path)))
    one_line(capsys, rc, "rig.toml", "has displacement programs", "no [actuator.program]")
    assert not (tmp_path / "out").exists()


def test_a_file_program_is_read_relative_to_its_campaign_and_keeps_the_path_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    from sequences.campaign import Campaign, parse_toml_model

    text = (SEQUENCES / "validation_programs.toml").read_text(encoding="utf-8")
    monkeypatch.chdir(tmp_path)   # elsewhere: the path is the campaign file's folder's
    camp = load_campaign(SEQUENCES / "validation_programs.toml")
    (quake,) = [t for t in camp.tests() if t.test_id == "file1_I1.00A"]
    assert quake.program is not None and Path(quake.program.path) == (
        SEQUENCES / "records" / "maurel_quake_x.csv")
    monkeypatch.chdir(SEQUENCES)  # a campaign read back from a log compares equal
    assert parse_toml_model("log", text, Campaign).model_dump() == camp.model_dump()
