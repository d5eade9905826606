"""The sequencer: plans as data, the envelope walk, the dry run (no hardware)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rig.core.config import default_rig_config
from rig.core.errors import LimitError
from sequences.campaign import Campaign, CurrentStep, load_campaign
from sequences.sequencer import (
    BeginTest,
    EndTest,
    Finish,
    Initialize,
    Pause,
    PlanOptions,
    Record,
    SetCurrent,
    Settle,
    StartMotion,
    StopMotion,
    check_envelope,
    dry_run,
    model_peak_force,
    plan,
)

ROOT = Path(__file__).resolve().parents[2]
LIMITS = default_rig_config().limits


def small(**kw: object) -> Campaign:
    base: dict[str, object] = dict(name="s", amplitude_mm=20.0, currents_A=[0.0, 0.5],
                                   frequencies_Hz=[1.0, 2.0], settle_cycles=3, record_cycles=4,
                                   cooling_pause_s=5.0)
    base.update(kw)
    return Campaign.model_validate(base)


def test_plan_is_the_documented_step_sequence() -> None:
    camp = small()
    steps = list(plan(camp))
    specs = camp.tests()
    assert steps[0] == Initialize() and steps[-1] == Finish()
    body = steps[1:-1]
    per_test = [
        BeginTest(specs[0]), SetCurrent(0.0), StartMotion(0.02, 1.0), Settle(3, 15, 0.02),
        Record(cycles=4), StopMotion(), EndTest(specs[0].test_id),
    ]
    assert body[:7] == per_test
    assert body[7:9] == [SetCurrent(0.0), Pause(5.0, "cooling")]
    assert body[9] == BeginTest(specs[1]) and body[11] == StartMotion(0.02, 2.0)
    # four tests, three pauses between them (none after the last)
    assert sum(isinstance(s, BeginTest) for s in steps) == 4
    assert sum(isinstance(s, Pause) for s in steps) == 3
    assert isinstance(body[-1], EndTest)


def test_plan_leaves_out_completed_tests_and_takes_options() -> None:
    camp = small(cooling_pause_s=0.0)
    ids = [t.test_id for t in camp.tests()]
    steps = list(plan(camp, skip=ids[:3], options=PlanOptions(settle_tolerance=0.05,
                                                             settle_timeout_cycles=2)))
    begins = [s.spec.test_id for s in steps if isinstance(s, BeginTest)]
    assert begins == ids[3:]
    assert Settle(3, 5, 0.05) in steps
    assert not any(isinstance(s, Pause) for s in steps)
    assert list(plan(camp, skip=ids)) == [Initialize(), Finish()]


def test_current_step_test_records_for_its_duration_with_the_step() -> None:
    camp = small(currents_A=[0.0], frequencies_Hz=[1.0], cooling_pause_s=0.0,
                 current_steps=[CurrentStep(from_A=0.2, to_A=0.8, frequency_Hz=2.0,
                                            duration_s=1.5)])
    steps = list(plan(camp))
    i = next(k for k, s in enumerate(steps) if isinstance(s, BeginTest)
             and s.spec.kind == "current_step")
    assert steps[i + 1] == SetCurrent(0.2)
    assert steps[i + 4] == Record(duration_s=1.5, step_to_a=0.8)
    with pytest.raises(ValueError):
        Record()
    with pytest.raises(ValueError):
        Record(cycles=2, duration_s=1.0)


def test_the_paper_matrices_fit_the_default_envelope() -> None:
    for name, n in (("identification", 54), ("validation", 48)):
        env = check_envelope(load_campaign(ROOT / "sequences" / f"{name}.toml"), LIMITS)
        assert env.tests == n
        assert env.max_amplitude_m == pytest.approx(0.0254)
    ident = check_envelope(load_campaign(ROOT / "sequences" / "identification.toml"), LIMITS)
    assert ident.max_velocity_m_s == pytest.approx(2 * math.pi * 3.0 * 0.0254)
    assert ident.max_current_a == 1.0 and ident.max_frequency_hz == 3.0
    assert ident.max_force_estimate_n is None


@pytest.mark.parametrize(("kw", "words"), [
    (dict(frequencies_Hz=[1.0, 8.0]),
     ("test I0.00A_f8.00Hz (#2 of campaign 's')", "peak velocity 1.005 m/s",
      "limits.max_velocity_m_s = 1", "(2 tests exceed the envelope")),
    (dict(amplitude_mm=51.0), ("test I0.00A_f1.00Hz (#1", "limits.max_stroke_mm = 50",
                               "(4 tests exceed")),
    (dict(currents_A=[0.0, 2.5]), ("test I2.50A_f1.00Hz (#3", "limits.max_current_A = 2")),
    (dict(frequencies_Hz=[21.0], amplitude_mm=1.0), ("max_frequency_hz = 20",)),
    (dict(currents_A=[0.0], frequencies_Hz=[1.0],
          current_steps=[CurrentStep(from_A=0.0, to_A=3.0, frequency_Hz=1.0, duration_s=1.0)]),
     ("test step_I0.00A-3.00A_f1.00Hz (#2", "coil current 3 A exceeds limits.max_current_A")),
])
def test_envelope_refuses_naming_the_test_and_the_limit(kw: dict, words: tuple) -> None:
    with pytest.raises(LimitError) as exc:
        check_envelope(small(**kw), LIMITS)
    msg = str(exc.value)
    for w in words:
        assert w in msg, msg
    assert "nothing was energised" in msg


def test_force_estimate_from_a_model() -> None:
    # Bingham: F = Fy sgn(v) + Cpo v; the peak is Fy + Cpo 2 pi f X (here at a sample point)
    est = model_peak_force("bingham", lambda i, f: {"Fy": 1000.0 * i, "Cpo": 2000.0},
                           margin=1.0, points=720)
    v = 2 * math.pi * 2.0 * 0.02
    assert est(1.0, 2.0, 0.02) == pytest.approx(1000.0 + 2000.0 * v, rel=1e-12)
    assert model_peak_force("bingham", lambda i, f: {"Fy": 100.0, "Cpo": 0.0})(
        0.0, 1.0, 0.01) == pytest.approx(125.0)  # default margin 1.25
    with pytest.raises(ValueError):
        model_peak_force("nope", lambda i, f: {})
    camp = small(currents_A=[0.0, 1.0])
    env = check_envelope(camp, LIMITS, est)
    assert env.max_force_estimate_n == pytest.approx(1000.0 + 2000.0 * v)
    lim = LIMITS.model_copy(update={"max_force_N": 1200.0})
    # 1000 + 2000 * 2 pi 1 Hz 0.02 m = 1251 N > 1200 N at 1 Hz (and at 2 Hz); 0 A is fine
    with pytest.raises(LimitError) as exc:
        check_envelope(camp, lim, est)
    assert str(exc.value) == (
        "test I1.00A_f1.00Hz (#3 of campaign 's'): estimated peak force 1251 N at 1 A, 1 Hz, "
        "20 mm exceeds limits.max_force_N = 1200 (2 tests exceed the envelope; nothing was "
        "energised)")


def test_dry_run_duration_and_lines() -> None:
    camp = small()
    d = dry_run(camp, LIMITS, slew_rate_a_s=10.0)
    # per test: ramp-in 1 + settle 3 + record 4 + ramp-out 1 = 9 cycles; 2 tests at 1 Hz and
    # 2 at 2 Hz; pauses 3 x 5 s; current ramps 0 -> 0.5 A (twice, after each pause) and the
    # final 0.5 -> 0 A at 10 A/s (the pause's ramp to 0 A too)
    cycles = 9 / 1.0 * 2 + 9 / 2.0 * 2
    ramps = 4 * 0.05
    assert d.duration_s == pytest.approx(cycles + 15.0 + ramps)
    assert d.tests == 4 and d.skipped == 0
    lines = d.lines()
    assert lines[0].startswith("initialize")
    assert lines[1] == "begin test 1 I0.00A_f1.00Hz (matrix): I=0 A f=1 Hz X=20 mm"
    assert lines[2] == "    ramp coil current to 0 A"
    assert lines[5] == "    record 4 cycles"
    assert lines[-1].startswith("finish")
    skipped = dry_run(camp, LIMITS, slew_rate_a_s=10.0,
                      skip=[t.test_id for t in camp.tests()[:2]])
    assert skipped.tests == 2 and skipped.skipped == 2
