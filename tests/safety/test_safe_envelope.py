"""Issue 13 items 3-4: the signed current range and bounded durations, checked first."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rig.core.config import default_rig_config
from rig.core.errors import LimitError
from sequences.campaign import Campaign, CurrentStep
from sequences.sequencer import check_envelope

LIMITS = default_rig_config().limits


def camp(**kw: object) -> Campaign:
    base: dict[str, object] = dict(name="s", amplitude_mm=20.0, currents_A=[0.0, 0.5],
                                   frequencies_Hz=[1.0, 2.0], settle_cycles=3, record_cycles=4)
    base.update(kw)
    return Campaign.model_validate(base)


@pytest.mark.parametrize(("kw", "words"), [
    (dict(currents_A=[0.0, -0.5]),
     ("test I-0.50A_f1.00Hz (#3", "coil current -0.5 A is below limits.min_current_A = 0",
      "unipolar")),
    (dict(currents_A=[0.0], frequencies_Hz=[1.0],
          current_steps=[CurrentStep(from_A=-0.3, to_A=0.5, frequency_Hz=1.0, duration_s=1.0)]),
     ("test step_I-0.30A-0.50A_f1.00Hz (#2", "-0.3 A is below limits.min_current_A")),
    (dict(currents_A=[0.0], frequencies_Hz=[1.0],
          current_steps=[CurrentStep(from_A=0.3, to_A=-0.5, frequency_Hz=1.0, duration_s=1.0)]),
     ("-0.5 A is below limits.min_current_A",)),
    (dict(frequencies_Hz=[1e-9]), ("frequency 1e-09 Hz is below limits.min_frequency_hz = 0.05",)),
    (dict(cooling_pause_s=1e300),
     ("campaign 's'", "a cooling pause of 1e+300 s exceeds limits.max_pause_s = 3600 s")),
    (dict(record_cycles=10**9), ("rig time", "exceeds limits.max_test_s = 3600 s")),
    (dict(currents_A=[0.0], frequencies_Hz=[1.0],
          current_steps=[CurrentStep(from_A=0.0, to_A=0.5, frequency_Hz=1.0, duration_s=1e9)]),
     ("exceeds limits.max_test_s",)),
])
def test_envelope_refuses_out_of_range_setpoints_and_durations(kw: dict, words: tuple) -> None:
    with pytest.raises(LimitError) as exc:
        check_envelope(camp(**kw), LIMITS)
    msg = str(exc.value)
    for w in words:
        assert w in msg, msg
    assert "nothing was energised" in msg


def test_a_bipolar_supply_allows_its_signed_range() -> None:
    lim = LIMITS.model_copy(update={"min_current_A": -1.0})
    env = check_envelope(camp(currents_A=[-0.5, 0.0, 0.5]), lim)
    assert env.min_current_a == -0.5 and env.max_current_a == 0.5
    with pytest.raises(LimitError, match=r"-1\.5 A is below limits\.min_current_A = -1"):
        check_envelope(camp(currents_A=[-1.5, 0.0]), lim)


def test_dry_run_refuses_a_negative_current_with_exit_2(tmp_path: Path) -> None:
    toml = tmp_path / "neg.toml"
    toml.write_text('name = "neg"\namplitude_mm = 10.0\ncurrents_A = [0.0, -0.5]\n'
                    'frequencies_Hz = [1.0]\n', encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "rig", "run", str(toml), "--dry-run"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "below limits.min_current_A" in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "runs").exists()
