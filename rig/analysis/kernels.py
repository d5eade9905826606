"""Compiled inner loops of the biviscous-family and NVEP fits (numba).

The fits of the piecewise-linear models are dominated by many tiny operations (a sort per
preyield shift, prefix sums, 3x3 solves), which interpreted numpy pays for in call overhead;
these kernels do the same arithmetic in one compiled pass. The NVEP kernels (the fit and the
force's parts and columns) serve ``rig fit`` and, tens of thousands of times per campaign,
``rig diagnose``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

Array = np.ndarray


@njit(cache=True)
def tanh(z: float) -> float:  # pragma: no cover - compiled
    """``tanh`` from one ``exp``: within 4e-16 of the library's everywhere, three times faster.

    Absolute, not relative, accuracy (near zero the relative error grows), which is what a
    force ``Fc tanh(v / w)`` needs; ``exp`` overflowing to inf gives exactly 1. The NVEP fits
    evaluate two per sample, which made the library's ``tanh`` most of their time.
    """
    return 1.0 - 2.0 / (np.exp(2.0 * z) + 1.0)


@njit(cache=True)
def spd_solve(A: Array, b: Array) -> tuple[Array, bool]:  # pragma: no cover - compiled
    """Solve A x = b for a small symmetric positive (semi)definite A by Cholesky.

    The system is equilibrated by its diagonal first; a pivot below 1e-12 (a condition number
    beyond about 1e12) reports failure instead of returning noise. Written out because LAPACK
    calls on 3x3 to 8x8 systems cost more in overhead than the arithmetic.
    """
    n = b.shape[0]
    D = np.empty(n)
    for i in range(n):
        D[i] = np.sqrt(A[i, i]) if A[i, i] > 0.0 else 0.0
        if D[i] == 0.0:
            return np.zeros(n), False
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = A[i, j] / (D[i] * D[j])
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if acc < 1e-12:
                    return np.zeros(n), False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    y = np.empty(n)
    for i in range(n):
        acc = b[i] / D[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]
    for i in range(n):
        x[i] /= D[i]
    return x, True


@njit(cache=True)
def spd_inverse_diagonal(A: Array) -> tuple[Array, bool]:  # pragma: no cover - compiled
    """Diagonal of the inverse of a small symmetric positive definite matrix (Cholesky)."""
    n = A.shape[0]
    out = np.empty(n)
    e = np.zeros(n)
    for k in range(n):
        e[:] = 0.0
        e[k] = 1.0
        x, ok = spd_solve(A, e)
        if not ok:
            return out, False
        out[k] = x[k]
    return out, True


@njit(cache=True)
def hbv_profile(
    v: Array, s: Array, F: Array, dvs: Array, vys: Array, offset: bool
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """Projected cost and (Cpr, Cpo, F0) over a (dv, vy) grid of the hysteretic biviscous model.

    For a fixed preyield shift ``dv`` and mean yield velocity ``vy`` (Fy = vy (Cpr - Cpo) and
    Cpr v0 = dv (Cpr - Cpo), eq 14) the force is linear in (Cpr, Cpo, F0): with
    u = v - s dv (s = sgn(a)), preyield samples (|u| <= vy) give Cpr u + Cpo s dv and postyield
    samples Cpr g vy + Cpo (v - g vy) with g = sgn(u). Every entry of the normal equations is a
    polynomial in (dv, vy) of ten sums over the preyield set; binning the samples by |u| on the
    vy grid turns those into prefix sums, so a whole grid costs one pass per dv. Where the
    unconstrained Cpo is negative the Cpo = 0 solution is taken; cells with Cpr <= Cpo cost inf.
    """
    nd = dvs.shape[0]
    M = vys.shape[0]
    N = v.shape[0]
    cost = np.full((nd, M), np.inf)
    sol = np.zeros((nd, M, 3))
    ff = 0.0
    sF = 0.0
    for i in range(N):
        ff += F[i] * F[i]
        sF += F[i]
    T = np.zeros(10)
    B = np.zeros((M + 1, 10))
    S = np.zeros(10)
    for a in range(nd):
        dv = dvs[a]
        # bin every sample by its preyield distance |v - s dv| on the vy grid (binary search):
        # a sample in bin j is preyield for every vy[j'] with j' >= j
        B[:, :] = 0.0
        T[:] = 0.0
        for i in range(N):
            u = v[i] - s[i] * dv
            w = abs(u)
            gi = 1.0 if u >= 0.0 else -1.0  # the postyield branch a sample would be on
            lo = 0
            hi = M
            while lo < hi:
                mid = (lo + hi) // 2
                if vys[mid] < w:
                    lo = mid + 1
                else:
                    hi = mid
            vi, si, fi = v[i], s[i], F[i]
            B[lo, 0] += 1.0
            B[lo, 1] += vi
            B[lo, 2] += vi * vi
            B[lo, 3] += si * vi
            B[lo, 4] += si
            B[lo, 5] += vi * fi
            B[lo, 6] += si * fi
            B[lo, 7] += gi * vi
            B[lo, 8] += gi
            B[lo, 9] += gi * fi
        for j in range(M + 1):
            for c in range(10):
                T[c] += B[j, c]
        S[:] = 0.0
        for j in range(M):
            vy = vys[j]
            for c in range(10):
                S[c] += B[j, c]
            n = S[0]
            n_post = N - n
            if n < 2 or n_post < 2:
                continue
            post_v = T[1] - S[1]
            post_v2 = T[2] - S[2]
            post_vF = T[5] - S[5]
            post_av = T[7] - S[7]
            post_sig = T[8] - S[8]
            post_sigF = T[9] - S[9]
            pre_uu = S[2] - 2.0 * dv * S[3] + dv * dv * n
            pre_us = S[3] - dv * n
            pre_uF = S[5] - dv * S[6]
            vy2n = vy * vy * n_post
            Gaa = pre_uu + vy2n
            Gab = dv * pre_us + vy * post_av - vy2n
            Gbb = dv * dv * n + post_v2 - 2.0 * vy * post_av + vy2n
            ga = pre_uF + vy * post_sigF
            gb = dv * S[6] + post_vF - vy * post_sigF
            if offset:
                Gac = S[1] - dv * S[4] + vy * post_sig
                Gbc = dv * S[4] + post_v - vy * post_sig
                Gcc = float(N)
                gc = sF
                c00 = Gbb * Gcc - Gbc * Gbc
                c01 = Gac * Gbc - Gab * Gcc
                c02 = Gab * Gbc - Gac * Gbb
                c11 = Gaa * Gcc - Gac * Gac
                c12 = Gab * Gac - Gaa * Gbc
                c22 = Gaa * Gbb - Gab * Gab
                det = Gaa * c00 + Gab * c01 + Gac * c02
                if det == 0.0:
                    continue
                A_ = (c00 * ga + c01 * gb + c02 * gc) / det
                B_ = (c01 * ga + c11 * gb + c12 * gc) / det
                C_ = (c02 * ga + c12 * gb + c22 * gc) / det
                red = A_ * ga + B_ * gb + C_ * gc
            else:
                det = Gaa * Gbb - Gab * Gab
                if det == 0.0:
                    continue
                A_ = (Gbb * ga - Gab * gb) / det
                B_ = (Gaa * gb - Gab * ga) / det
                C_ = 0.0
                red = A_ * ga + B_ * gb
            if B_ < 0.0:
                # the constrained optimum lies on Cpo = 0: solve for (Cpr, F0) alone
                if offset:
                    det2 = Gaa * Gcc - Gac * Gac
                    if det2 == 0.0:
                        continue
                    A_ = (Gcc * ga - Gac * gc) / det2
                    C_ = (Gaa * gc - Gac * ga) / det2
                    red = A_ * ga + C_ * gc
                else:
                    A_ = ga / Gaa
                    C_ = 0.0
                    red = A_ * ga
                B_ = 0.0
            if A_ <= B_:
                continue
            cost[a, j] = ff - red
            sol[a, j, 0] = A_
            sol[a, j, 1] = B_
            sol[a, j, 2] = C_
    return cost, sol


@njit(cache=True)
def _hbv_assign(
    v: Array, s: Array, F: Array, q: Array, pre_out: Array, sig_out: Array
) -> float:  # pragma: no cover - compiled
    c = 0.0
    for i in range(v.shape[0]):
        pre = q[2] * (v[i] - s[i] * q[3])
        lo = q[1] * v[i] - q[0]
        hi = q[1] * v[i] + q[0]
        if pre >= hi:
            fh = hi
            pre_out[i] = False
            sig_out[i] = 1.0
        elif pre <= lo:
            fh = lo
            pre_out[i] = False
            sig_out[i] = -1.0
        else:
            fh = pre
            pre_out[i] = True
            sig_out[i] = 0.0
        r = F[i] - fh - q[4]
        c += r * r
    return c


@njit(cache=True)
def hbv_polish(
    v: Array, s: Array, F: Array, q0: Array, free: Array, max_passes: int
) -> tuple[Array, float, int]:  # pragma: no cover - compiled
    """Branch-assignment Gauss-Newton on q = (Fy, Cpo, Cpr, v0, F0) over the ``free`` entries.

    Each pass solves the linear least-squares problem of the current branch assignment; a pass
    is kept when it lowers the cost and keeps Fy, v0 >= 0 and Cpr > Cpo >= 0; the loop ends
    when no sample changes branch.
    """
    N = v.shape[0]
    nf = free.shape[0]
    q = q0.copy()
    pre = np.zeros(N, dtype=np.bool_)
    sig = np.zeros(N)
    cost = _hbv_assign(v, s, F, q, pre, sig)
    pre_n = np.zeros(N, dtype=np.bool_)
    sig_n = np.zeros(N)
    passes = 0
    col = np.zeros(5)
    for _ in range(max_passes):
        passes += 1
        A = np.zeros((nf, nf))
        g = np.zeros(nf)
        for i in range(N):
            if pre[i]:
                col[0] = 0.0
                col[1] = 0.0
                col[2] = v[i] - s[i] * q[3]
                col[3] = -s[i] * q[2]
                fh = q[2] * (v[i] - s[i] * q[3])
            else:
                col[0] = sig[i]
                col[1] = v[i]
                col[2] = 0.0
                col[3] = 0.0
                fh = q[1] * v[i] + sig[i] * q[0]
            col[4] = 1.0
            r = F[i] - fh - q[4]
            for a in range(nf):
                ca = col[free[a]]
                g[a] += ca * r
                for b in range(a, nf):
                    A[a, b] += ca * col[free[b]]
        for a in range(nf):
            for b in range(a):
                A[a, b] = A[b, a]
        # equilibrated Cholesky (velocities ~1e-2 against damping ~1e4)
        step, ok = spd_solve(A, g)
        if not ok:
            break
        # a full step may move many samples across a branch: halve it until the cost falls
        accepted = False
        for _h in range(6):
            qn = q.copy()
            for a in range(nf):
                qn[free[a]] += step[a]
            # project onto the constraints: Fy, Cpo, v0 >= 0 and Cpr > Cpo
            qn[0] = max(qn[0], 0.0)
            qn[1] = max(qn[1], 0.0)
            qn[3] = max(qn[3], 0.0)
            qn[2] = max(qn[2], qn[1] * (1.0 + 1e-9) + 1e-12)
            cn = _hbv_assign(v, s, F, qn, pre_n, sig_n)
            if cn < cost * (1.0 - 1e-12):
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break
        same = True
        for i in range(N):
            if pre_n[i] != pre[i] or sig_n[i] != sig[i]:
                same = False
                break
        if cost - cn < 1e-9 * cost:
            same = True  # converged in cost: a few samples trading branches
        q = qn
        cost = cn
        pre[:] = pre_n
        sig[:] = sig_n
        if same:
            break
    return q, cost, passes


# ----------------------------------------------------------------------------- NVEP


@njit(cache=True)
def nnls_small(G: Array, b: Array, ff: float, ncon: int) -> tuple[Array, float]:
    """Minimise th'G th - 2 b'th + ff with th[:ncon] >= 0, enumerating the active sets."""
    p = b.shape[0]
    best = np.zeros(p)
    best_c = ff
    for mask in range(1 << ncon):
        keep = np.zeros(p, dtype=np.bool_)
        for j in range(p):
            keep[j] = True if j >= ncon else ((mask >> j) & 1) == 0
        idx = np.flatnonzero(keep)
        k = idx.shape[0]
        if k == 0:
            continue
        Gk = np.empty((k, k))
        bk = np.empty(k)
        for a in range(k):
            bk[a] = b[idx[a]]
            for c in range(k):
                Gk[a, c] = G[idx[a], idx[c]]
        th_k, ok = spd_solve(Gk, bk)
        if not ok:
            continue
        ok = True
        for a in range(k):
            if idx[a] < ncon and th_k[a] < 0.0:
                ok = False
        if not ok:
            continue
        cst = ff
        for a in range(k):
            cst -= th_k[a] * bk[a]
        if cst < best_c:
            best_c = cst
            best[:] = 0.0
            for a in range(k):
                best[idx[a]] = th_k[a]
        if mask == 0:
            break  # the unconstrained solution is feasible: it is the optimum
    return best, max(best_c, 0.0)


@njit(cache=True)
def nvep_projected(
    x: Array, v: Array, F: Array, phis: Array, offset: bool
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """Variable projection of NVEP over rows of (vy, eps_y, eps_c).

    For each row, the exact nonnegative (Kve, Cve, Cvi, Fc) and free offset; returns the costs
    and the linear parameters.
    """
    K = phis.shape[0]
    N = x.shape[0]
    p = 5 if offset else 4
    costs = np.empty(K)
    thetas = np.zeros((K, 5))
    ff = 0.0
    for i in range(N):
        ff += F[i] * F[i]
    col = np.zeros(5)
    for k in range(K):
        vy, ey, ec = phis[k, 0], phis[k, 1], phis[k, 2]
        G = np.zeros((p, p))
        b = np.zeros(p)
        for i in range(N):
            svi = 0.5 * (1.0 + tanh((abs(v[i]) - vy) / (4.0 * ey)))
            sve = 1.0 - svi
            col[0] = sve * x[i]
            col[1] = sve * v[i]
            col[2] = svi * v[i]
            col[3] = tanh(v[i] / (4.0 * ec))
            col[4] = 1.0
            for a in range(p):
                b[a] += col[a] * F[i]
                for c in range(a, p):
                    G[a, c] += col[a] * col[c]
        for a in range(p):
            for c in range(a):
                G[a, c] = G[c, a]
        th, cst = nnls_small(G, b, ff, 4)
        costs[k] = cst
        for a in range(p):
            thetas[k, a] = th[a]
    return costs, thetas


@njit(cache=True)
def _nvep_normal(
    x: Array, v: Array, F: Array, q: Array, offset: bool, Ty: Array, Tc: Array
) -> tuple[float, Array, Array]:  # pragma: no cover - compiled
    """Cost, J'J and J'r of NVEP at q = (Kve, Cve, Cvi, Fc, ln vy, ln ey, ln ec[, F0]).

    ``Ty``, ``Tc``: the two tanh of every sample at q, as :func:`_nvep_cost` left them. The
    Jacobian's rows are written out and J'J, J'r taken by BLAS: accumulating the 36 products
    per sample in a loop cost a third more.
    """
    p = 8 if offset else 7
    Kve, Cve, Cvi, Fc = q[0], q[1], q[2], q[3]
    vy, ey, ec = np.exp(q[4]), np.exp(q[5]), np.exp(q[6])
    F0 = q[7] if offset else 0.0
    n = x.shape[0]
    J = np.empty((n, p))
    res = np.empty(n)
    cost = 0.0
    for i in range(n):
        gi = (abs(v[i]) - vy) / (4.0 * ey)
        T = Ty[i]
        svi = 0.5 * (1.0 + T)
        sve = 1.0 - svi
        dS = 0.5 * (1.0 - T * T)
        Sc = Tc[i]
        fve = Kve * x[i] + Cve * v[i]
        diff = Cvi * v[i] - fve
        r = F[i] - (sve * fve + svi * Cvi * v[i] + Sc * Fc + F0)
        res[i] = r
        cost += r * r
        J[i, 0] = sve * x[i]
        J[i, 1] = sve * v[i]
        J[i, 2] = svi * v[i]
        J[i, 3] = Sc
        J[i, 4] = diff * dS * (-vy / (4.0 * ey))
        J[i, 5] = diff * dS * (-gi)
        J[i, 6] = Fc * (1.0 - Sc * Sc) * (-v[i] / (4.0 * ec))
        if offset:
            J[i, 7] = 1.0
    return cost, J.T @ J, J.T @ res


@njit(cache=True)
def _nvep_cost(
    x: Array, v: Array, F: Array, q: Array, offset: bool, Ty: Array, Tc: Array
) -> float:  # pragma: no cover - compiled
    """The NVEP cost at q; every sample's two tanh are left in ``Ty``, ``Tc``."""
    Kve, Cve, Cvi, Fc = q[0], q[1], q[2], q[3]
    vy, ey, ec = np.exp(q[4]), np.exp(q[5]), np.exp(q[6])
    F0 = q[7] if offset else 0.0
    cost = 0.0
    for i in range(x.shape[0]):
        T = tanh((abs(v[i]) - vy) / (4.0 * ey))
        Sc = tanh(v[i] / (4.0 * ec))
        Ty[i] = T
        Tc[i] = Sc
        svi = 0.5 * (1.0 + T)
        r = F[i] - ((1.0 - svi) * (Kve * x[i] + Cve * v[i]) + svi * Cvi * v[i]
                    + Sc * Fc + F0)
        cost += r * r
    return cost


@njit(cache=True)
def nvep_lm(
    x: Array, v: Array, F: Array, q0: Array, lower: Array, upper: Array, offset: bool,
    max_iter: int, tol: float,
) -> tuple[Array, float, int, bool]:  # pragma: no cover - compiled
    """Projected Levenberg-Marquardt on the NVEP cost within box bounds."""
    q = np.minimum(np.maximum(q0, lower), upper)
    n = x.shape[0]
    Ty, Tc = np.empty(n), np.empty(n)  # the tanh at q, and at a trial step
    Ty2, Tc2 = np.empty(n), np.empty(n)
    _nvep_cost(x, v, F, q, offset, Ty, Tc)
    cost, A, g = _nvep_normal(x, v, F, q, offset, Ty, Tc)
    p = g.shape[0]
    lam = 1e-3
    nfev = 1
    converged = False
    for _ in range(max_iter):
        d = np.maximum(np.diag(A).copy(), 1e-300)
        improved = False
        for _inner in range(12):
            M = A.copy()
            gg = g.copy()
            for a in range(p):
                M[a, a] += lam * d[a]
            step, ok = spd_solve(M, gg)
            if not ok:
                lam *= 4.0
                continue
            # parameters held at a bound that the step pushes outwards are frozen, and the
            # step is solved again for the others (a clipped step is not a descent direction)
            frozen = False
            for a in range(p):
                if (q[a] <= lower[a] and step[a] < 0.0) or (q[a] >= upper[a] and step[a] > 0.0):
                    frozen = True
                    for c in range(p):
                        M[a, c] = 0.0
                        M[c, a] = 0.0
                    M[a, a] = 1.0
                    gg[a] = 0.0
            if frozen:
                step, ok = spd_solve(M, gg)
                if not ok:
                    lam *= 4.0
                    continue
            # predicted decrease of the cost under the local linear model
            pred = 0.0
            for a in range(p):
                pred += step[a] * gg[a]
            if pred < tol * cost:
                converged = True
                break
            qn = np.minimum(np.maximum(q + step, lower), upper)
            cn = _nvep_cost(x, v, F, qn, offset, Ty2, Tc2)
            nfev += 1
            if cn < cost:
                rel = (cost - cn) / max(cost, 1e-300)
                q = qn
                Ty, Ty2 = Ty2, Ty
                Tc, Tc2 = Tc2, Tc
                cost, A, g = _nvep_normal(x, v, F, q, offset, Ty, Tc)
                lam = max(lam / 3.0, 1e-12)
                improved = True
                if rel < tol:
                    converged = True
                break
            lam *= 4.0
        if converged or not improved:
            converged = True
            break
    return q, cost, nfev, converged


@njit(cache=True)
def nvep_parts(q: Array, x: Array, v: Array) -> tuple[Array, Array]:  # pragma: no cover
    """The NVEP force's viscous (Cve, Cvi) and yield (Kve, Fc) parts at q, sample by sample.

    The diagnosis evaluates them some twenty thousand times per campaign; as numpy array
    expressions each costs a dozen passes and temporaries over the test.
    """
    n = x.shape[0]
    Kve, Cve, Cvi, Fc = q[0], q[1], q[2], q[3]
    vy, wy, wc = np.exp(q[4]), 4.0 * np.exp(q[5]), 4.0 * np.exp(q[6])
    visc = np.empty(n)
    yld = np.empty(n)
    for i in range(n):
        svi = 0.5 * (1.0 + tanh((abs(v[i]) - vy) / wy))
        sve = 1.0 - svi
        visc[i] = (sve * Cve + svi * Cvi) * v[i]
        yld[i] = sve * Kve * x[i] + Fc * tanh(v[i] / wc)
    return visc, yld


@njit(cache=True)
def nvep_columns(q: Array, x: Array, v: Array) -> Array:  # pragma: no cover - compiled
    """The NVEP's linear columns (Kve, Cve, Cvi, Fc, offset) at q's shape parameters."""
    n = x.shape[0]
    vy, wy, wc = np.exp(q[4]), 4.0 * np.exp(q[5]), 4.0 * np.exp(q[6])
    A = np.empty((n, 5))
    for i in range(n):
        svi = 0.5 * (1.0 + tanh((abs(v[i]) - vy) / wy))
        sve = 1.0 - svi
        A[i, 0] = sve * x[i]
        A[i, 1] = sve * v[i]
        A[i, 2] = svi * v[i]
        A[i, 3] = tanh(v[i] / wc)
        A[i, 4] = 1.0
    return A
