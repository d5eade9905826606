"""The plant: a damper on a dynamometer, advanced in virtual time.

The device emulators talk to the plant only through :class:`Plant`: the actuator emulator sets
the drive (sine amplitude, frequency, running), the supply emulator sets the coil current, and the
DAQ emulator asks for the sensor readings at the sample times it streams. Time is whatever the
caller passes in, so the simulation is deterministic and runs as fast as its consumer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rig.analysis.models import Motion, nvep

Array = np.ndarray


@dataclass(frozen=True)
class SensorBlock:
    """Sensor readings at the requested sample times, SI units."""

    t: Array
    x_m: Array
    F_N: Array
    I_A: Array
    T_C: Array


@dataclass(frozen=True)
class PlantState:
    """Instantaneous state, for the actuator's measured position and status bits."""

    t: float
    x_m: float
    v_m_s: float
    F_N: float
    I_A: float
    T_C: float
    running: bool


class Plant(Protocol):
    """What the device emulators may ask of the physics."""

    @property
    def t(self) -> float:
        """Virtual time of the last computed sample [s]."""
        ...

    def set_drive(self, amplitude_m: float, frequency_hz: float, running: bool) -> None:
        """Command the actuator: sine amplitude and frequency, motion on or off."""
        ...

    def set_program(self, x_m: Array, rate_hz: float) -> None:
        """Follow a displacement history from now, in place of the sine, through the servo's lag.

        Points are ``1 / rate_hz`` apart, linear in between; the last point is held.
        """
        ...

    def stop_program(self) -> None:
        """Freeze the program's reference at its present value."""
        ...

    def set_current(self, current_a: float) -> None:
        """Command the coil supply output current [A] (0 when the output is off)."""
        ...

    def run(self, t: Array) -> SensorBlock:
        """Advance through the strictly increasing sample times ``t`` (all > ``self.t``)."""
        ...

    def state(self) -> PlantState:
        """The state at ``self.t``."""
        ...


@dataclass
class SimplePlantParams:
    """Parameters of :class:`SimplePlant`: an NVEP damper whose force scales with current."""

    Kve: float = 2.0e4
    Cve: float = 2.0e3
    Cvi_0: float = 1.2e3
    Cvi_per_A: float = 1.5e3
    Fc_0: float = 60.0
    Fc_per_A: float = 1400.0
    vy: float = 0.02
    eps_y: float = 0.004
    eps_c: float = 0.003
    ramp_cycles: float = 1.0
    coil_tau_s: float = 0.02
    temperature_C: float = 25.0
    servo_tau_s: float = 0.004   # first-order lag of a program's position loop


class SimplePlant:
    """A minimal plant: ideal sine actuator with amplitude ramps, first-order coil, NVEP damper.

    The full physics (servo bandwidth, optional effects, sensor noise) lives in the physics
    plant; this one exists so the device emulators have a plant with a known answer.
    """

    def __init__(self, params: SimplePlantParams | None = None) -> None:
        self.p = params or SimplePlantParams()
        self._t = 0.0
        self._phase = 0.0
        self._amp = 0.0  # current (ramped) amplitude
        self._amp_cmd = 0.0
        self._freq = 1.0
        self._running = False
        self._i = 0.0
        self._i_cmd = 0.0
        self._last = PlantState(0.0, 0.0, 0.0, 0.0, 0.0, self.p.temperature_C, False)
        # a displacement program: table, rate, start time; None while the sine runs
        self._prog: Array | None = None
        self._prog_rate = 1.0
        self._prog_t0 = 0.0
        self._prog_stop: float | None = None   # frozen program time
        self._xp = 0.0   # actuator position under a program

    @property
    def t(self) -> float:
        """Virtual time of the last computed sample [s]."""
        return self._t

    def set_drive(self, amplitude_m: float, frequency_hz: float, running: bool) -> None:
        """Command the actuator (a sine; ends a program, from where the actuator is)."""
        if self._prog is not None:
            if not running:
                self.stop_program()
                return
            self._prog = None
            self._amp = 0.0
            self._phase = 0.0
        self._amp_cmd = float(amplitude_m)
        self._freq = float(frequency_hz)
        self._running = bool(running)

    def set_program(self, x_m: Array, rate_hz: float) -> None:
        """Follow a displacement history from now, through a first-order servo lag."""
        if self._prog is None:
            self._xp = self._amp * math.sin(self._phase)
        self._prog = np.asarray(x_m, dtype=float).copy()
        self._prog_rate = float(rate_hz)
        self._prog_t0 = self._t
        self._prog_stop = None
        self._amp = self._amp_cmd = 0.0

    def stop_program(self) -> None:
        """Freeze the program's reference where it is."""
        if self._prog is not None and self._prog_stop is None:
            self._prog_stop = self._t - self._prog_t0

    def _ref(self, t: Array) -> Array:
        assert self._prog is not None
        tau = t - self._prog_t0
        if self._prog_stop is not None:
            tau = np.minimum(tau, self._prog_stop)
        k = np.arange(len(self._prog)) / self._prog_rate
        return np.interp(tau, k, self._prog)

    def _run_program(self, t: Array) -> tuple[Array, Array, Array]:
        """Position, velocity, acceleration of the actuator following the program's reference."""
        tau_s = self.p.servo_tau_s
        r = self._ref(np.concatenate([[self._t], t]))
        n = len(t)
        x = np.empty(n)
        v = np.empty(n)
        xp, tp = self._xp, self._t
        for k in range(n):
            dt = t[k] - tp
            slope = (r[k + 1] - r[k]) / dt
            e = math.exp(-dt / tau_s)
            xp = r[k + 1] - tau_s * slope + (xp - r[k] + tau_s * slope) * e
            x[k] = xp
            v[k] = (r[k + 1] - xp) / tau_s
            tp = t[k]
        self._xp = xp
        a = np.gradient(v, t) if n > 1 else np.zeros(n)
        return x, v, a

    def set_current(self, current_a: float) -> None:
        """Command the coil current."""
        self._i_cmd = float(current_a)

    def run(self, t: Array) -> SensorBlock:
        """Advance through the sample times ``t``."""
        t = np.asarray(t, dtype=float)
        n = len(t)
        x = np.empty(n)
        v = np.empty(n)
        a = np.empty(n)
        cur = np.empty(n)
        p = self.p
        w = 2.0 * math.pi * self._freq
        target = self._amp_cmd if self._running else 0.0
        rate = max(self._amp_cmd, 1e-6) * self._freq / max(p.ramp_cycles, 1e-9)
        tp = self._t
        if self._prog is not None:
            x, v, a = self._run_program(t)
        for k in range(n if self._prog is None else 0):
            dt = t[k] - tp
            tp = t[k]
            step = rate * dt
            self._amp = min(self._amp + step, target) if self._amp < target else max(
                self._amp - step, target
            )
            self._phase = (self._phase + w * dt) % (2.0 * math.pi)
            self._i += (self._i_cmd - self._i) * (1.0 - math.exp(-dt / p.coil_tau_s))
            x[k] = self._amp * math.sin(self._phase)
            v[k] = self._amp * w * math.cos(self._phase)
            a[k] = -self._amp * w * w * math.sin(self._phase)
            cur[k] = self._i
        if self._prog is not None:
            for k in range(n):
                dt = t[k] - tp
                tp = t[k]
                self._i += (self._i_cmd - self._i) * (1.0 - math.exp(-dt / p.coil_tau_s))
                cur[k] = self._i
        i_abs = np.abs(cur)
        params = {
            "Kve": p.Kve, "Cve": p.Cve, "vy": p.vy, "eps_y": p.eps_y, "eps_c": p.eps_c,
            "Cvi": 0.0, "Fc": 0.0,
        }
        base = nvep(Motion(t, x, v, a), params)
        sve_free = {**params, "Kve": 0.0, "Cve": 0.0}
        unit_cvi = nvep(Motion(t, x, v, a), {**sve_free, "Cvi": 1.0})
        unit_fc = nvep(Motion(t, x, v, a), {**sve_free, "Fc": 1.0})
        cvi = p.Cvi_0 + p.Cvi_per_A * i_abs
        F = base + cvi * unit_cvi + (p.Fc_0 + p.Fc_per_A * i_abs) * unit_fc
        temp = np.full(n, p.temperature_C)
        if n:
            self._t = float(t[-1])
            self._last = PlantState(self._t, float(x[-1]), float(v[-1]), float(F[-1]),
                                    float(cur[-1]), p.temperature_C,
                                    self._amp > 0.0 or self._prog is not None)
        return SensorBlock(t, x, F, cur, temp)

    def state(self) -> PlantState:
        """The state at the last computed sample."""
        return self._last
