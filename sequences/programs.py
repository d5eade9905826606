"""Displacement programs beyond the sine: triangle, chirp, seeded random, a recorded history.

A program is data (a pydantic model, ``kind`` names it); :func:`render` turns it into a
displacement history x(t) [m] about mid-stroke at a given rate. Before anything is sent to a
drive, :func:`check_program` checks the whole history against the rig's envelope: stroke,
velocity, acceleration and, given an estimate of the damper (a yield force and a damping
coefficient), the actuator's force capacity. :func:`waveform_blocks` cuts a rendered history
into Modbus FC16 blocks of at most 123 registers for a drive that plays a waveform table, and
refuses a table larger than the drive's buffer.

Kinds (SI inside, unit suffixes at the edges):

* ``triangle``: constant-velocity strokes of +-``stroke_mm`` at each of ``velocities_m_s``
  (``strokes`` strokes per velocity), the reversals rounded at ``turn_accel_m_s2`` (a parabolic
  blend), so the force-velocity curve can be read off the constant-velocity parts;
* ``chirp``: ``amplitude_mm`` sine swept linearly from ``f0_hz`` to ``f1_hz`` over
  ``duration_s``, with a half-second cosine taper in and out;
* ``random``: band-limited Gaussian displacement (``rms_mm``, up to ``band_hz``), from
  ``seed``, tapered in and out;
* ``file``: the ``x`` column of a recording CSV (an earthquake response), or the window
  ``start_s`` .. ``end_s`` of it, resampled linearly to the rate, its mean removed and tapered
  in and out over half a second (so it starts and ends at rest at mid-stroke).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rig.core.config import Limits
from rig.core.errors import LimitError, RecordingError

Array = np.ndarray

#: registers per Modbus FC16 write (the protocol allows at most 123)
FC16_MAX_REGISTERS = 123


class _Program(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Triangle(_Program):
    """Constant-velocity strokes (the force-velocity test)."""

    kind: Literal["triangle"] = "triangle"
    velocities_m_s: list[Annotated[float, Field(gt=0.0)]] = Field(min_length=1)
    stroke_mm: float = Field(gt=0.0)
    strokes: int = Field(default=4, ge=2)
    turn_accel_m_s2: float = Field(default=20.0, gt=0.0)


class Chirp(_Program):
    """A linear sine sweep."""

    kind: Literal["chirp"] = "chirp"
    amplitude_mm: float = Field(gt=0.0)
    f0_hz: float = Field(ge=0.0)
    f1_hz: float = Field(gt=0.0)
    duration_s: float = Field(gt=1.0)


class Random(_Program):
    """Band-limited Gaussian displacement from a seed."""

    kind: Literal["random"] = "random"
    rms_mm: float = Field(gt=0.0)
    band_hz: float = Field(gt=0.0)
    duration_s: float = Field(gt=1.0)
    seed: int = 0


class FileHistory(_Program):
    """The displacement of a recording (e.g. an earthquake response).

    Optionally a window ``start_s`` .. ``end_s`` of it (seconds from its first sample).
    """

    kind: Literal["file"] = "file"
    path: str
    scale: float = Field(default=1.0, gt=0.0)
    start_s: float = Field(default=0.0, ge=0.0)
    end_s: float | None = Field(default=None, gt=0.0)


Program = Triangle | Chirp | Random | FileHistory

_TAPER_S = 0.5


def _taper(t: Array) -> Array:
    span = t[-1] - t[0]
    a = np.clip((t - t[0]) / _TAPER_S, 0.0, 1.0)
    b = np.clip((t[0] + span - t) / _TAPER_S, 0.0, 1.0)
    return 0.25 * (1 - np.cos(math.pi * a)) * (1 - np.cos(math.pi * b))


def _triangle(p: Triangle, rate_hz: float) -> tuple[Array, Array]:
    """Strokes between -X and +X at each velocity, reversals at the turn acceleration.

    Per velocity: from rest at mid-stroke, accelerate to +vel, cruise, reverse so that the
    stroke ends exactly at +-X, ``strokes`` times, then stop at mid-stroke.
    """
    X = p.stroke_mm * 1e-3
    acc = p.turn_accel_m_s2
    dt = 1.0 / rate_hz
    out: list[float] = [0.0]
    for vel in p.velocities_m_s:
        if vel * vel / acc >= X:
            raise LimitError(f"triangle: {vel:g} m/s cannot reverse within the stroke "
                             f"{p.stroke_mm:g} mm at turn_accel_m_s2 = {p.turn_accel_m_s2:g}")
        x, v, s, flips = 0.0, 0.0, 1.0, 0
        for _ in range(int(1e7)):
            stop = v * v / (2.0 * acc)
            if flips < p.strokes:
                if s * v > 0 and s * x + stop + abs(v) * dt >= X:
                    s, flips = -s, flips + 1  # reverse: the stroke ends within a step of s X
                target = s * vel
            else:
                # last leg: brake so as to stop at mid-stroke
                if abs(v) < 1e-12:
                    break
                target = 0.0 if s * x + stop >= 0.0 else s * vel
            dv = float(np.clip(target - v, -acc * dt, acc * dt))
            v_new = v + dv
            x += 0.5 * (v + v_new) * dt
            v = v_new
            out.append(x)
        if abs(x) > 1e-9:
            # the braking stopped within a step of mid-stroke: a cosine move from rest to rest
            # back to it, with a peak acceleration of half the turn acceleration
            n = max(3, math.ceil(math.pi * math.sqrt(2.0 * abs(x) / acc) * rate_hz))
            tau = np.linspace(0.0, 1.0, n)[1:]
            out.extend((x * 0.5 * (1.0 + np.cos(math.pi * tau))).tolist())
    xs = np.asarray(out)
    return np.arange(len(xs)) / rate_hz, xs


def render(program: Program, rate_hz: float) -> tuple[Array, Array]:
    """The displacement history (t [s], x [m] about mid-stroke) of a program."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise LimitError(f"program rate must be a positive number of hertz, got {rate_hz}")
    if isinstance(program, Triangle):
        return _triangle(program, rate_hz)
    if isinstance(program, Chirp):
        t = np.arange(round(program.duration_s * rate_hz)) / rate_hz
        k = (program.f1_hz - program.f0_hz) / program.duration_s
        phase = 2.0 * math.pi * (program.f0_hz * t + 0.5 * k * t * t)
        return t, program.amplitude_mm * 1e-3 * np.sin(phase) * _taper(t)
    if isinstance(program, Random):
        n = round(program.duration_s * rate_hz)
        t = np.arange(n) / rate_hz
        rng = np.random.default_rng(program.seed)
        spec = np.fft.rfft(rng.normal(size=n))
        f = np.fft.rfftfreq(n, 1.0 / rate_hz)
        spec[f > program.band_hz] = 0.0
        spec[0] = 0.0
        x = np.fft.irfft(spec, n) * _taper(t)
        return t, x * program.rms_mm * 1e-3 / float(np.std(x))
    from rig.recording import read_recording

    try:
        rec = read_recording(Path(program.path))
    except RecordingError as err:
        raise LimitError(f"program file {err}") from None
    span = float(rec.t[-1] - rec.t[0])
    end = span if program.end_s is None else min(program.end_s, span)
    if end - program.start_s < 2.0 * _TAPER_S:
        raise LimitError(f"program file {program.path}: window {program.start_s:g} .. "
                         f"{end:g} s of a {span:g} s recording is shorter than "
                         f"{2 * _TAPER_S:g} s")
    t = np.arange(0.0, end - program.start_s, 1.0 / rate_hz)
    x = np.interp(t + program.start_s, rec.t - rec.t[0], rec.x) * program.scale
    return t, (x - float(np.mean(x))) * _taper(t)


def check_program(
    t: Array, x: Array, limits: Limits, max_accel_m_s2: float | None = None,
    damper_yield_N: float = 0.0, damper_c_Ns_m: float = 0.0, moving_mass_kg: float = 0.0,
) -> dict[str, float]:
    """Check a whole rendered program against the envelope; returns its peaks.

    Raises :class:`LimitError` (one line naming the limit and where it is first exceeded) for
    the stroke, the velocity, the acceleration (when ``max_accel_m_s2`` is given) and the force
    the actuator must deliver, estimated as ``damper_yield_N + damper_c_Ns_m |v| + m |a|``.
    """
    if len(t) < 3 or not (np.all(np.isfinite(x)) and np.all(np.isfinite(t))):
        raise LimitError("program must have >= 3 finite samples")
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    peaks = {"stroke_m": float(np.max(np.abs(x))), "velocity_m_s": float(np.max(np.abs(v))),
             "accel_m_s2": float(np.max(np.abs(a)))}
    force = (damper_yield_N * (np.abs(v) > 0) + damper_c_Ns_m * np.abs(v)
             + moving_mass_kg * np.abs(a))
    peaks["force_N"] = float(np.max(force))

    def first(mask: Array) -> float:
        return float(t[int(np.argmax(mask))])

    if peaks["stroke_m"] * 1e3 > limits.max_stroke_mm:
        raise LimitError(f"program displacement {peaks['stroke_m'] * 1e3:.4g} mm (first at "
                         f"t = {first(np.abs(x) * 1e3 > limits.max_stroke_mm):.3f} s) exceeds "
                         f"limits.max_stroke_mm = {limits.max_stroke_mm:g}")
    if peaks["velocity_m_s"] > limits.max_velocity_m_s:
        raise LimitError(f"program velocity {peaks['velocity_m_s']:.4g} m/s (first at t = "
                         f"{first(np.abs(v) > limits.max_velocity_m_s):.3f} s) exceeds "
                         f"limits.max_velocity_m_s = {limits.max_velocity_m_s:g}")
    if max_accel_m_s2 is not None and peaks["accel_m_s2"] > max_accel_m_s2:
        raise LimitError(f"program acceleration {peaks['accel_m_s2']:.4g} m/s^2 (first at t = "
                         f"{first(np.abs(a) > max_accel_m_s2):.3f} s) exceeds the actuator's "
                         f"{max_accel_m_s2:g} m/s^2")
    if peaks["force_N"] > limits.max_force_N:
        raise LimitError(f"program needs an estimated {peaks['force_N']:.4g} N (first at t = "
                         f"{first(force > limits.max_force_N):.3f} s), beyond "
                         f"limits.max_force_N = {limits.max_force_N:g}")
    return peaks


def waveform_blocks(x: Array, scale_m: float, capacity: int,
                    block: int = FC16_MAX_REGISTERS) -> list[tuple[int, list[int]]]:
    """Cut a history into FC16 blocks (offset, int16 register values) for a waveform table.

    ``scale_m`` is the SI value of one register count. Refused (:class:`LimitError`, nothing
    built) when the table is larger than ``capacity`` points or a value does not fit int16.
    """
    if not 1 <= block <= FC16_MAX_REGISTERS:
        raise LimitError(f"FC16 block of {block} registers (expected 1-{FC16_MAX_REGISTERS})")
    if len(x) > capacity:
        raise LimitError(f"waveform table of {len(x)} points exceeds the drive's buffer of "
                         f"{capacity} points")
    counts = np.round(np.asarray(x) / scale_m)
    if np.any(np.abs(counts) > 32767):
        raise LimitError(f"waveform value {float(np.max(np.abs(x))):g} m does not fit the "
                         f"register (int16 x {scale_m:g} m)")
    regs = [int(c) & 0xFFFF for c in counts]
    return [(k, regs[k:k + block]) for k in range(0, len(regs), block)]
