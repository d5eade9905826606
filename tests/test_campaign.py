"""Campaign files: the shipped matrices, run order, ids, and malformed files."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.core.errors import ConfigError
from sequences.campaign import Campaign, load_campaign, matrix_id, parse_toml_model

ROOT = Path(__file__).resolve().parents[1]

BASE = """
name = "t"
amplitude_mm = 25.4
currents_A = [0.0, 0.5, 1.0]
frequencies_Hz = [1.0, 2.0]
settle_cycles = 2
record_cycles = 4
"""


def campaign(extra: str = "", base: str = BASE) -> Campaign:
    return parse_toml_model("c.toml", base + extra, Campaign)


def test_identification_matrix_is_table_1() -> None:
    c = load_campaign(ROOT / "sequences" / "identification.toml")
    tests = c.tests()
    assert len(tests) == 54
    assert sorted({t.current_a for t in tests}) == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    freqs = sorted({t.frequency_hz for t in tests})
    assert freqs == [1.0 + 0.25 * k for k in range(9)]
    assert {t.amplitude_m for t in tests} == {0.0254}
    assert len({t.test_id for t in tests}) == 54
    assert [t.index for t in tests] == list(range(54))
    assert tests[0].test_id == "I0.00A_f1.00Hz"
    assert tests[1].test_id == "I0.00A_f1.25Hz"  # currents outer, frequencies inner
    assert tests[-1].test_id == "I1.00A_f3.00Hz"
    assert all(t.kind == "matrix" for t in tests)


def test_validation_matrix_is_table_2() -> None:
    c = load_campaign(ROOT / "sequences" / "validation.toml")
    tests = c.tests()
    assert len(tests) == 48
    assert sorted({t.current_a for t in tests}) == [0.0, 0.1, 0.3, 0.5, 0.7, 0.9]
    assert sorted({t.frequency_hz for t in tests}) == [1.125 + 0.25 * k for k in range(8)]
    # three decimals are kept where the setpoint needs them
    assert tests[0].test_id == "I0.00A_f1.125Hz"
    assert "I0.90A_f2.875Hz" in {t.test_id for t in tests}


def test_test_ids() -> None:
    assert matrix_id(0.4, 2.0) == "I0.40A_f2.00Hz"
    assert matrix_id(1.0, 1.125) == "I1.00A_f1.125Hz"
    assert matrix_id(0.0, 2.875) == "I0.00A_f2.875Hz"


def test_random_order_is_a_seeded_permutation() -> None:
    listed = campaign().tests()
    a = campaign('order = "random"\nseed = 7\n').tests()
    b = campaign('order = "random"\nseed = 7\n').tests()
    c = campaign('order = "random"\nseed = 8\n').tests()
    ids = [t.test_id for t in a]
    assert ids == [t.test_id for t in b]
    assert ids != [t.test_id for t in c]
    assert sorted(ids) == sorted(t.test_id for t in listed)
    assert ids != [t.test_id for t in listed]
    assert [t.index for t in a] == list(range(6))
    # the order is pinned: a Python or library update must not silently reorder a campaign
    assert ids == ["I1.00A_f1.00Hz", "I0.00A_f1.00Hz", "I1.00A_f2.00Hz", "I0.50A_f2.00Hz",
                   "I0.00A_f2.00Hz", "I0.50A_f1.00Hz"]


def test_reference_test_repeats_every_n() -> None:
    c = campaign('order = "reference"\nreference_every = 4\n'
                 'reference_current_A = 0.5\nreference_frequency_Hz = 2.0\n')
    tests = c.tests()
    kinds = [t.kind for t in tests]
    # ref, 4 matrix, ref, 2 matrix, ref
    assert kinds == ["reference"] + ["matrix"] * 4 + ["reference"] + ["matrix"] * 2 + ["reference"]
    refs = [t for t in tests if t.kind == "reference"]
    assert [t.test_id for t in refs] == [
        "I0.50A_f2.00Hz_ref1", "I0.50A_f2.00Hz_ref2", "I0.50A_f2.00Hz_ref3"
    ]
    assert all(t.current_a == 0.5 and t.frequency_hz == 2.0 for t in refs)
    # the matrix test at the reference setpoint keeps its own id
    assert "I0.50A_f2.00Hz" in {t.test_id for t in tests}
    assert len({t.test_id for t in tests}) == len(tests) == 9


def test_current_steps_follow_the_matrix() -> None:
    c = campaign("""
cooling_pause_s = 5.0
[[current_steps]]
from_A = 0.0
to_A = 1.0
frequency_Hz = 2.0
duration_s = 1.6
[[current_steps]]
from_A = 0.0
to_A = 1.0
frequency_Hz = 2.0
duration_s = 1.6
amplitude_mm = 10.0
""")
    tests = c.tests()
    assert len(tests) == 8
    s1, s2 = tests[6], tests[7]
    assert s1.kind == s2.kind == "current_step"
    assert s1.test_id == "step_I0.00A-1.00A_f2.00Hz"
    assert s2.test_id == "step_I0.00A-1.00A_f2.00Hz_2"
    assert s1.step_from_a == 0.0 and s1.current_a == 1.0
    assert s1.record_cycles == 4  # 1.6 s at 2 Hz is 3.2 cycles -> 4
    assert s1.record_s == 1.6
    assert s2.amplitude_m == pytest.approx(0.010)
    assert c.cooling_pause_s == 5.0


def test_tests_are_frozen() -> None:
    t = campaign().tests()[0]
    with pytest.raises(AttributeError):
        t.current_a = 2.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("extra", "base", "needle"),
    [
        ("amplitude_mm = -1\n", BASE.replace("amplitude_mm = 25.4\n", ""),
         "field 'amplitude_mm': Input should be greater than 0 (got -1)"),
        ("", BASE.replace("currents_A = [0.0, 0.5, 1.0]\n", ""),
         "field 'currents_A': required field is missing"),
        ("curents_A = [1.0]\n", BASE, "field 'curents_A': unknown field"),
        ("", BASE.replace("[1.0, 2.0]", "[1.0, -2.0]"),
         "field 'frequencies_Hz': every frequency must be a positive number of hertz, got -2.0"),
        ("", BASE.replace("[0.0, 0.5, 1.0]", "[0.0, 0.5, 0.5]"),
         "field 'currents_A': duplicate value 0.5 A"),
        ("", BASE.replace("[0.0, 0.5, 1.0]", '["a"]'), "field 'currents_A[0]'"),
        ('order = "random"\n', BASE, "field 'seed': required when order = \"random\""),
        ('order = "shuffled"\n', BASE,
         "field 'order': Input should be 'as_listed', 'random' or 'reference' (got 'shuffled')"),
        ('order = "reference"\nreference_every = 3\nreference_current_A = 0.4\n', BASE,
         "field 'reference_frequency_Hz': required when order = \"reference\""),
        ("reference_every = 3\n", BASE, "field 'reference_every': only allowed when order"),
        ("[[current_steps]]\nfrom_A = 0.0\nto_A = 1.0\nfrequency_Hz = 2.0\n", BASE,
         "field 'current_steps[0].duration_s': required field is missing"),
        ("[[current_steps]]\nfrom_A = 0\nto_A = 1\nfrequency_Hz = 2\nduration_s = 1\nx = 2\n",
         BASE, "field 'current_steps[0].x': unknown field"),
        ("record_cycles = 0\n", BASE.replace("record_cycles = 4\n", ""),
         "field 'record_cycles': Input should be greater than or equal to 1 (got 0)"),
        ("currents_A = [0.0\n", "", "c.toml: not valid TOML"),
    ],
)
def test_malformed_campaign_names_the_field(extra: str, base: str, needle: str) -> None:
    with pytest.raises(ConfigError) as ei:
        campaign(extra, base)
    msg = str(ei.value)
    assert msg.startswith("c.toml: ")
    assert needle in msg


def test_load_campaign_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(BASE.replace("settle_cycles = 2", "settle_cycles = 'two'"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.toml: field 'settle_cycles': Input should be a "
                                          r"valid integer"):
        load_campaign(p)
    with pytest.raises(ConfigError, match=r"missing\.toml: no such file"):
        load_campaign(tmp_path / "missing.toml")
