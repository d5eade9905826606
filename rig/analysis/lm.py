"""The least-squares solvers of the time-domain fits (:mod:`rig.analysis.timedomain`).

:func:`levenberg_marquardt` is a bounded Levenberg-Marquardt on the normal equations, for few
parameters and many residuals with an analytic (sensitivity) Jacobian; :func:`scipy_fd` is the
straightforward baseline the benchmark measures it against (scipy's trust-region reflective
least squares with a finite-difference Jacobian).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

Array = np.ndarray

__all__ = ["LMResult", "levenberg_marquardt", "scipy_fd"]


@dataclass
class LMResult:
    """A solver's end point: parameters, half the sum of squares, evaluations, why it stopped."""

    x: Array
    cost: float
    nfev: int
    success: bool
    message: str


def levenberg_marquardt(resid: Any, jac: Any, q0: Array, lo: Array, hi: Array,
                         max_iter: int, ftol: float = 1e-5) -> LMResult:
    """Bounded Levenberg-Marquardt on the normal equations (few parameters, many residuals).

    Steps are clipped to the box; the damping adapts (divided by 3 on success, times 4 on
    failure). Converged when an accepted step lowers the cost by less than ``ftol`` relative.
    """
    q = np.clip(q0, lo, hi)
    r = resid(q)
    cost = float(r @ r)
    lam = 1e-3
    nfev = 1
    J = jac(q)
    for _ in range(max_iter):
        G = J.T @ J
        g = J.T @ r
        d = np.maximum(np.diag(G), 1e-12)
        accepted = False
        for _ in range(12):
            try:
                step = np.linalg.solve(G + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            qn = np.clip(q + step, lo, hi)
            rn = resid(qn)
            nfev += 1
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn < cost:
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            return LMResult(q, 0.5 * cost, nfev, True, "no further decrease of the cost")
        rel = (cost - cn) / max(cost, 1e-300)
        q, r, cost = qn, rn, cn
        lam = max(lam / 3.0, 1e-9)
        if rel < ftol:
            return LMResult(q, 0.5 * cost, nfev, True,
                             f"relative cost decrease below {ftol:g}")
        J = jac(q)
    return LMResult(q, 0.5 * cost, nfev, False, "iteration limit reached")


def scipy_fd(resid: Any, q0: Array, lo: Array, hi: Array, max_iter: int) -> LMResult:
    """The straightforward baseline: scipy's trust-region reflective, finite-difference Jacobian."""
    from scipy.optimize import least_squares

    q0 = np.clip(q0, lo + 1e-9, np.where(np.isfinite(hi), hi - 1e-9, hi))
    res = least_squares(resid, q0, bounds=(lo, hi), method="trf", x_scale="jac",
                        max_nfev=max_iter, ftol=1e-5, xtol=1e-8)
    return LMResult(res.x, float(res.cost), int(res.nfev) * (len(q0) + 1), bool(res.success),
                     str(res.message))
