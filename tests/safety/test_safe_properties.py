"""Issue 13 item 16: mangled inputs never give a traceback and never pass as garbage.

Property tests (hypothesis, derandomized so every run tries the same cases) of the three
readers of user files: the recording CSV reader, the campaign schema and the rig config. Each
either refuses the input with its own error (naming the file) or returns a value that keeps
every promise of the format; any other exception fails.
"""

from __future__ import annotations

import math
import tomllib
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rig.core.config import default_rig_config, dump_rig_config, parse_rig_config
from rig.core.errors import ConfigError, LimitError, RecordingError
from rig.recording import PHYSICAL_RANGE, format_recording, read_recording
from sequences.campaign import Campaign, parse_toml_model
from sequences.sequencer import check_envelope

SETTINGS = settings(derandomize=True, max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

_t = np.arange(40) / 100.0
GOOD = format_recording(_t, {"x_mm": 10 * np.sin(2 * math.pi * _t), "F_N": 50 * np.cos(_t),
                             "I_A": np.full(40, 0.2)},
                        {"frequency_Hz": 1.0, "current_A": 0.2})


@st.composite
def mangled(draw: st.DrawFn) -> str:
    """A valid recording with a few random edits: bytes replaced, cut, inserted, lines dropped."""
    text = GOOD
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["replace", "insert", "delete", "drop_line", "number"]))
        i = draw(st.integers(0, max(0, len(text) - 1)))
        if kind == "replace":
            text = text[:i] + draw(st.text(min_size=1, max_size=3)) + text[i + 1:]
        elif kind == "insert":
            text = text[:i] + draw(st.sampled_from(
                [",", "\n", ";", "\ufeff", "nan", "inf", "-", "1e308", "\x00", " "])) + text[i:]
        elif kind == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 30)):]
        elif kind == "drop_line":
            lines = text.splitlines()
            k = draw(st.integers(0, len(lines) - 1))
            text = "\n".join(lines[:k] + lines[k + 1:])
        else:
            num = draw(st.floats(allow_nan=True, allow_infinity=True))
            text = text[:i] + repr(num) + text[i:]
    return text


@SETTINGS
@given(mangled())
def test_the_recording_reader_refuses_or_returns_a_sound_recording(text: str) -> None:
    try:
        rec = read_recording("mangled.csv", text)
    except RecordingError as err:
        assert str(err).startswith("mangled.csv: ")
        return
    assert len(rec.t) >= 4 and len(rec.t) == len(rec.x) == len(rec.F)
    assert np.all(np.isfinite(rec.t)) and np.all(np.isfinite(rec.x)) and np.all(np.isfinite(rec.F))
    assert np.all(np.diff(rec.t) > 0)
    for base, arr in (("x", rec.x), ("F", rec.F), ("I", rec.I)):
        if arr is not None:
            lo, hi, _ = PHYSICAL_RANGE[base]
            finite = arr[np.isfinite(arr)]
            assert np.all((finite >= lo) & (finite <= hi))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


SCALARS = st.one_of(st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=8).filter(lambda s: "\n" not in s))
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=4))
BASE_CAMPAIGN: dict[str, Any] = {
    "name": "p", "amplitude_mm": 20.0, "currents_A": [0.0, 0.5], "frequencies_Hz": [1.0, 2.0],
    "settle_cycles": 2, "record_cycles": 3, "cooling_pause_s": 1.0,
}
KEYS = [*BASE_CAMPAIGN, "order", "seed", "reference_every", "reference_current_A",
        "reference_frequency_Hz", "description", "unknown_key"]


@SETTINGS
@given(st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=4))
def test_the_campaign_schema_refuses_or_gives_a_campaign_inside_its_promises(
        changes: dict[str, Any]) -> None:
    data = {**BASE_CAMPAIGN, **changes}
    text = "\n".join(f"{k} = {_toml_value(v)}" for k, v in data.items()) + "\n"
    try:
        camp = parse_toml_model("c.toml", text, Campaign)
    except ConfigError as err:
        assert str(err).startswith("c.toml: ")
        return
    assert camp.amplitude_mm > 0 and math.isfinite(camp.amplitude_mm)
    assert all(isinstance(x, float) and math.isfinite(x) for x in camp.currents_A)
    assert all(isinstance(f, float) and f > 0 and math.isfinite(f) for f in camp.frequencies_Hz)
    assert type(camp.record_cycles) is int and camp.record_cycles >= 1
    assert type(camp.settle_cycles) is int and camp.settle_cycles >= 0
    limits = default_rig_config().limits
    try:
        env = check_envelope(camp, limits)
    except LimitError as err:
        assert "nothing was energised" in str(err)
        return
    assert limits.min_current_A <= env.min_current_a and env.max_current_a <= limits.max_current_A
    assert env.max_frequency_hz <= limits.max_frequency_hz


RIG_TEXT = dump_rig_config(default_rig_config())
RIG_DATA = tomllib.loads(RIG_TEXT)


def _paths(d: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _paths(v, (*prefix, k))
        else:
            out.append((*prefix, k))
    return out


RIG_PATHS = _paths(RIG_DATA)


def _set(d: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    out = dict(d)
    if len(path) == 1:
        out[path[0]] = value
    else:
        out[path[0]] = _set(out[path[0]], path[1:], value)
    return out


def _dump(d: dict[str, Any], prefix: str = "") -> str:
    flat = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    text = "\n".join(flat) + "\n"
    for k, v in d.items():
        if isinstance(v, dict):
            name = f"{prefix}.{k}" if prefix else k
            text += f"\n[{name}]\n" + _dump(v, name)
    return text


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(RIG_PATHS), VALUES), min_size=1, max_size=3))
def test_the_rig_config_refuses_or_gives_a_config_of_the_right_types(
        changes: list[tuple[tuple[str, ...], Any]]) -> None:
    data = RIG_DATA
    for path, value in changes:
        data = _set(data, path, value)
    try:
        cfg = parse_rig_config(_dump(data), "rig.toml")
    except ConfigError as err:
        assert str(err).startswith("rig.toml")
        return
    lim = cfg.limits
    for name in ("max_force_N", "max_stroke_mm", "max_velocity_m_s", "max_current_A"):
        v = getattr(lim, name)
        assert type(v) is float and v > 0 and math.isfinite(v)
    assert lim.min_current_A <= 0 <= lim.max_current_A
    link = cfg.actuator.link
    if link.kind == "tcp":
        assert type(link.port) is int and 1 <= link.port <= 65535
    assert type(cfg.daq.sample_rate_hz) in (int, float)
