"""The open-world term library: functions of the normalised kinematics, with their symmetry.

Each :class:`Term` is a function of (x, v) normalised by the test's amplitude and peak speed
(or, for a key marked ``@``, by the campaign's ``x_ref`` and ``v_ref``), optionally times the
coil current; its parity in x and in v says which class of mechanism it can stand for.
:mod:`rig.diagnose.openworld` selects a sparse set of them on a residual, and
:mod:`sim.physics.unexplained` plays a selected set back on the simulated load cell: both use
this one library, which is why it lives below both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

Array = np.ndarray

__all__ = ["BY_KEY", "CAMPAIGN_PREFIX", "CURRENT_SUFFIX", "REF_KEYS", "REVERSAL_WIDTH",
           "SIGN_WIDTH",
           "TERMS", "Term", "known_term", "library", "term_columns"]

SIGN_WIDTH = 0.05  # sgn(v) smoothing, as a fraction of the test's peak velocity
REVERSAL_WIDTH = 0.15  # how far past a reversal (fraction of the peak velocity) the term acts


@dataclass(frozen=True)
class Term:
    """One library function of the normalised kinematics (xn, vn)."""

    name: str
    f: Callable[[Array, Array], Array]
    x_parity: str  # "even" or "odd" in x
    v_parity: str  # "even" or "odd" in v


def _sg(v: Array) -> Array:
    return np.tanh(v / SIGN_WIDTH)


def _rev(x: Array, v: Array) -> Array:
    return np.tanh(v / SIGN_WIDTH) * np.exp(-np.abs(v) / REVERSAL_WIDTH)


_BASE: tuple[Term, ...] = (
    # odd in v, even in x: damping-like and friction-like forces
    Term("sgn(v)", lambda x, v: _sg(v), "even", "odd"),
    Term("v", lambda x, v: v, "even", "odd"),
    Term("v|v|", lambda x, v: v * np.abs(v), "even", "odd"),
    Term("v^3", lambda x, v: v**3, "even", "odd"),
    Term("sgn(v) x^2", lambda x, v: _sg(v) * x**2, "even", "odd"),
    Term("sgn(v) x^4", lambda x, v: _sg(v) * x**4, "even", "odd"),
    Term("v x^2", lambda x, v: v * x**2, "even", "odd"),
    Term("reversal", _rev, "even", "odd"),
    # odd in x, even in v: spring-like forces
    Term("x", lambda x, v: x, "odd", "even"),
    Term("x^3", lambda x, v: x**3, "odd", "even"),
    Term("x^5", lambda x, v: x**5, "odd", "even"),
    Term("x |v|", lambda x, v: x * np.abs(v), "odd", "even"),
    # even in both: compression and extension differ
    Term("|v|", lambda x, v: np.abs(v), "even", "even"),
    Term("x^2", lambda x, v: x**2, "even", "even"),
    Term("x^4", lambda x, v: x**4, "even", "even"),
    # odd in both: a force that turns with the loop (phase-like)
    Term("x sgn(v)", lambda x, v: x * _sg(v), "odd", "odd"),
    Term("x v", lambda x, v: x * v, "odd", "odd"),
    Term("x^3 sgn(v)", lambda x, v: x**3 * _sg(v), "odd", "odd"),
)

TERMS = _BASE  #: the library's functions of (x, v)
CURRENT_SUFFIX = " I"
CAMPAIGN_PREFIX = "@"  # a term in the campaign's units (x / X_ref, v / V_ref), not the test's


def library(with_current: bool) -> list[tuple[str, Term, bool, bool]]:
    """(key, term, times current, campaign-normalised) for every library column."""
    out = []
    for camp in (False, True):
        for t in _BASE:
            out.append(((CAMPAIGN_PREFIX if camp else "") + t.name, t, False, camp))
            if with_current:
                out.append(((CAMPAIGN_PREFIX if camp else "") + t.name + CURRENT_SUFFIX, t,
                            True, camp))
    return out


BY_KEY: dict[str, tuple[Term, bool, bool]] = {k: (t, c, a) for k, t, c, a in library(True)}
REF_KEYS = ("x_ref", "v_ref")


def term_columns(keys: Sequence[str], x: Array, v: Array, current_a: float | Array,
                 amplitude_m: float, frequency_hz: float,
                 refs: Mapping[str, float] | None = None) -> Array:
    """The library columns ``keys`` (N per newton of coefficient) on samples (x, v) [m, m/s].

    ``amplitude_m`` and ``frequency_hz`` are the test's (the per-test normalisation),
    ``refs`` the campaign's ``x_ref`` [m] and ``v_ref`` [m/s] (terms marked @).
    """
    X = max(abs(amplitude_m), 1e-9)
    V = max(2.0 * math.pi * frequency_hz * X, 1e-12)
    xn, vn = x / X, v / V
    xr = vr = None
    if refs is not None:
        xr, vr = x / refs["x_ref"], v / refs["v_ref"]
    Z = np.empty((len(x), len(keys)))
    for j, k in enumerate(keys):
        term, times_i, camp = BY_KEY[k]
        if camp:
            if xr is None or vr is None:
                raise ValueError(f"term {k!r} needs the campaign's x_ref and v_ref")
            col = term.f(xr, vr)
        else:
            col = term.f(xn, vn)
        Z[:, j] = col * current_a if times_i else col
    return Z


def known_term(key: str) -> bool:
    """Whether ``key`` names a library term."""
    return key in BY_KEY
