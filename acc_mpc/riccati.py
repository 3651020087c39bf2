r"""A structure-exploiting interior-point QP solver for the MPC's OCP-QPs (numba).

The QP of one SQP iteration, in the step ``Δz_k = (Δx_k, Δu_k)`` of each stage, is::

    min  Σ_k ½ Δz_kᵀ H_k Δz_k + g_kᵀ Δz_k  +  ½ Δx_Nᵀ H_N Δx_N + g_Nᵀ Δx_N
         + Σ_k Σ_{j soft} (ρ_kj σ_kj + ½ R_kj σ_kj²)
    s.t. Δx_{k+1} = A_k Δx_k + B_k Δu_k,   Δx_0 = 0
         c_kj + J_kj Δz_k ≥ 0                 (hard rows j)
         c_kj + J_kj Δz_k + σ_kj ≥ 0, σ_kj ≥ 0  (soft rows j)

with ``nx = 3`` and a scalar input. It is solved by a primal-dual interior-point method with
Mehrotra's predictor-corrector: for every active row a slack ``t ≥ 0`` and multiplier ``λ ≥ 0``
(soft rows also ``σ ≥ 0`` with multiplier ``ν ≥ 0``). Each Newton system eliminates, row by row,
``σ, ν, t`` and ``λ`` (all diagonal) — with ``D = 1/(R + ν/σ)`` and ``Ω = 1/(D + t/λ)`` (``Ω = λ/t``
for a hard row), a row adds ``Ω·J_jᵀJ_j`` to its stage Hessian — and solves the remaining
equality-constrained LQ problem by a Riccati recursion. The cost of an iteration is linear in N and
in the number of rows, a few microseconds here, which is why the SQP built on it meets the MPC's
time budget where general sparse QP solvers do not (measured in docs/mpc.md).

Infeasible starts are fine (the row residuals are driven to zero); every soft row is feasible by
construction, so only the hard rows (power limit, brake and ISO acceleration bounds) can make a QP
infeasible, and those are simple bounds on ``u`` that always admit braking.

Compiled with NumPy's floating-point error model (``error_model="numpy"``): a division by zero gives
±inf or NaN instead of raising, so the hot loops carry no zero checks; a non-finite step is caught
after each iteration (status below), and the step-length test computes its quotient for every row
and keeps it only where it counts.

Status codes: 0 converged, 1 stopped before convergence (iteration limit, or a numerical problem
after some progress: the last finite iterate is returned), 2 numerical breakdown at the start.
Convergence is judged on residuals scaled by the data (``1 + max|c|``, ``1 + max(|g|, ρ)``).
"""

from __future__ import annotations

import numpy as np

from vehicle_models.compiled import njit

__all__ = ["STATUS", "solve_ocp_qp"]

STATUS = {0: "converged", 1: "iteration limit", 2: "numerical breakdown"}


@njit(cache=True, nogil=True, error_model="numpy")
def _riccati_factor(A, B, Qt, HN, P, Hux, Huu):
    """Backward Riccati on the condensed stage Hessians ``Qt`` (N,4,4); fills P, Hux, Huu.
    Returns False on a non-positive pivot."""
    n = A.shape[0]
    for i in range(3):
        for j in range(3):
            P[n, i, j] = HN[i, j]
    tmp = np.empty((3, 3))
    PB = np.empty(3)
    for k in range(n - 1, -1, -1):
        Pn = P[k + 1]
        Ak = A[k]
        Bk = B[k]
        # PA = P_{k+1} A_k, PB = P_{k+1} B_k
        for i in range(3):
            acc = 0.0
            for r in range(3):
                acc += Pn[i, r] * Bk[r]
            PB[i] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for r in range(3):
                    acc += Pn[i, r] * Ak[r, j]
                tmp[i, j] = acc
        huu = Qt[k, 3, 3]
        for r in range(3):
            huu += Bk[r] * PB[r]
        if not (huu > 1e-12):
            return False
        Huu[k] = huu
        for j in range(3):
            acc = Qt[k, 3, j]
            for r in range(3):
                acc += PB[r] * Ak[r, j]
            Hux[k, j] = acc
        for i in range(3):
            for j in range(3):
                acc = Qt[k, i, j]
                for r in range(3):
                    acc += Ak[r, i] * tmp[r, j]
                P[k, i, j] = acc - Hux[k, i] * Hux[k, j] / huu
        # symmetrise against round-off
        for i in range(3):
            for j in range(i + 1, 3):
                avg = 0.5 * (P[k, i, j] + P[k, j, i])
                P[k, i, j] = avg
                P[k, j, i] = avg
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _riccati_solve(A, B, Hux, Huu, qt, qN, dz, dxN):
    """Vector pass: the step minimising ½ΔᵀQ̃Δ + q̃ᵀΔ under the dynamics (Δx_0 = 0)."""
    n = A.shape[0]
    p0, p1, p2 = qN[0], qN[1], qN[2]
    kff = np.empty(n)
    for k in range(n - 1, -1, -1):
        hu = qt[k, 3] + B[k, 0] * p0 + B[k, 1] * p1 + B[k, 2] * p2
        kf = -hu / Huu[k]
        kff[k] = kf
        q0 = qt[k, 0] + A[k, 0, 0] * p0 + A[k, 1, 0] * p1 + A[k, 2, 0] * p2 + Hux[k, 0] * kf
        q1 = qt[k, 1] + A[k, 0, 1] * p0 + A[k, 1, 1] * p1 + A[k, 2, 1] * p2 + Hux[k, 1] * kf
        q2 = qt[k, 2] + A[k, 0, 2] * p0 + A[k, 1, 2] * p1 + A[k, 2, 2] * p2 + Hux[k, 2] * kf
        p0, p1, p2 = q0, q1, q2
    x0, x1, x2 = 0.0, 0.0, 0.0
    for k in range(n):
        du = kff[k] - (Hux[k, 0] * x0 + Hux[k, 1] * x1 + Hux[k, 2] * x2) / Huu[k]
        dz[k, 0] = x0
        dz[k, 1] = x1
        dz[k, 2] = x2
        dz[k, 3] = du
        y0 = A[k, 0, 0] * x0 + A[k, 0, 1] * x1 + A[k, 0, 2] * x2 + B[k, 0] * du
        y1 = A[k, 1, 0] * x0 + A[k, 1, 1] * x1 + A[k, 1, 2] * x2 + B[k, 1] * du
        y2 = A[k, 2, 0] * x0 + A[k, 2, 1] * x1 + A[k, 2, 2] * x2 + B[k, 2] * du
        x0, x1, x2 = y0, y1, y2
    dxN[0] = x0
    dxN[1] = x1
    dxN[2] = x2


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _ratio(x, dx, frac, alpha):
    """``alpha``, or the step at which ``x + step·dx`` keeps only ``1 − frac`` of ``x`` if smaller.

    Written without branches (the quotient is computed whatever the sign of ``dx`` and then selected):
    which rows block the step is data-dependent, and mispredicted branches cost more than the
    divisions they would skip. The same result: the quotient only counts where ``dx < 0``."""
    a = -frac * x / dx
    return a if (dx < 0.0) & (a < alpha) else alpha


@njit(cache=True, nogil=True, error_model="numpy")
def _max_step(t, dt, lam, dlam, s, ds, nu, dnu, act, sft, frac):
    """The largest step in (0, 1] keeping ``frac`` of each active slack and multiplier positive
    (``t, λ`` of every active row, ``σ, ν`` of the soft ones): one pass over the rows."""
    alpha = 1.0
    n, m = t.shape
    for k in range(n):
        for j in range(m):
            if act[k, j]:
                alpha = _ratio(t[k, j], dt[k, j], frac, alpha)
                alpha = _ratio(lam[k, j], dlam[k, j], frac, alpha)
                if sft[k, j]:
                    alpha = _ratio(s[k, j], ds[k, j], frac, alpha)
                    alpha = _ratio(nu[k, j], dnu[k, j], frac, alpha)
    return alpha


@njit(cache=True, nogil=True, error_model="numpy")
def solve_ocp_qp(A, B, H, g, HN, gN, c0, J, rho, R, soft, active, tol, max_iter):
    """Solve the OCP-QP of the module docstring.

    Shapes: ``A (N,3,3)``, ``B (N,3)``, ``H (N,4,4)``, ``g (N,4)``, ``HN (3,3)``, ``gN (3,)``,
    ``c0, rho, R, active (N,m)``, ``J (N,m,4)``, ``soft (m,)`` bool. Returns
    ``(dz (N,4), dxN (3,), lam (N,m), sigma (N,m), status, iterations, mu)``.
    """
    n, m = c0.shape
    act = np.zeros((n, m), dtype=np.bool_)
    sft = np.zeros((n, m), dtype=np.bool_)
    n_c = 0
    for k in range(n):
        for j in range(m):
            if active[k, j] > 0.5:
                act[k, j] = True
                n_c += 1
                if soft[j]:
                    sft[k, j] = True
                    n_c += 1
    dz = np.zeros((n, 4))
    dxN = np.zeros(3)
    t = np.ones((n, m))
    lam = np.ones((n, m))
    s = np.ones((n, m))
    nu = np.ones((n, m))
    for k in range(n):
        for j in range(m):
            phi = c0[k, j]
            if sft[k, j]:
                s[k, j] = max(-phi, 0.0) + 1.0
                t[k, j] = phi + s[k, j]
                half = 0.5 * (rho[k, j] + R[k, j] * s[k, j])
                lam[k, j] = max(half, 1e-3)
                nu[k, j] = max(half, 1e-3)
            elif act[k, j]:
                t[k, j] = max(phi, 1.0)
                lam[k, j] = 1.0
    if n_c == 0:
        n_c = 1
    Qt = np.empty((n, 4, 4))
    qt = np.empty((n, 4))
    P = np.empty((n + 1, 3, 3))
    Hux = np.empty((n, 3))
    Huu = np.empty(n)
    grad = np.empty((n, 4))
    r_t = np.zeros((n, m))
    r_s = np.zeros((n, m))
    Om = np.zeros((n, m))
    Ds = np.zeros((n, m))
    d_z = np.empty((n, 4))
    d_xN = np.empty(3)
    dlam = np.zeros((n, m))
    ds = np.zeros((n, m))
    dt = np.zeros((n, m))
    dnu = np.zeros((n, m))
    r_lam = np.zeros((n, m))
    r_nu = np.zeros((n, m))
    es_a = np.zeros((n, m))
    bt_a = np.zeros((n, m))
    gN_cur = np.empty(3)
    dz_good = np.zeros((n, 4))
    dxN_good = np.zeros(3)
    scale_p = 1.0
    scale_d = 1.0
    for k in range(n):
        for i in range(4):
            scale_d = max(scale_d, 1.0 + abs(g[k, i]))
        for j in range(m):
            if act[k, j]:
                scale_p = max(scale_p, 1.0 + abs(c0[k, j]))
                scale_d = max(scale_d, 1.0 + rho[k, j])
    status = 1
    it = 0
    mu = 0.0
    for it in range(1, max_iter + 1):
        # --- residuals -----------------------------------------------------------------------
        mu = 0.0
        res_p = 0.0
        res_d = 0.0
        for k in range(n):
            z0, z1, z2, z3 = dz[k, 0], dz[k, 1], dz[k, 2], dz[k, 3]
            # the stage's sums in registers (the same terms in the same order as through memory)
            g0 = g[k, 0] + H[k, 0, 0] * z0 + H[k, 0, 1] * z1 + H[k, 0, 2] * z2 + H[k, 0, 3] * z3
            g1 = g[k, 1] + H[k, 1, 0] * z0 + H[k, 1, 1] * z1 + H[k, 1, 2] * z2 + H[k, 1, 3] * z3
            g2 = g[k, 2] + H[k, 2, 0] * z0 + H[k, 2, 1] * z1 + H[k, 2, 2] * z2 + H[k, 2, 3] * z3
            g3 = g[k, 3] + H[k, 3, 0] * z0 + H[k, 3, 1] * z1 + H[k, 3, 2] * z2 + H[k, 3, 3] * z3
            for j in range(m):
                if not act[k, j]:
                    continue
                j0, j1, j2, j3 = J[k, j, 0], J[k, j, 1], J[k, j, 2], J[k, j, 3]
                phi = c0[k, j] + j0 * z0 + j1 * z1 + j2 * z2 + j3 * z3
                if sft[k, j]:
                    r_t[k, j] = phi + s[k, j] - t[k, j]
                    r_s[k, j] = rho[k, j] + R[k, j] * s[k, j] - lam[k, j] - nu[k, j]
                    mu += nu[k, j] * s[k, j]
                    res_d = max(res_d, abs(r_s[k, j]))
                else:
                    r_t[k, j] = phi - t[k, j]
                lkj = lam[k, j]
                mu += lkj * t[k, j]
                res_p = max(res_p, abs(r_t[k, j]))
                g0 -= lkj * j0
                g1 -= lkj * j1
                g2 -= lkj * j2
                g3 -= lkj * j3
            grad[k, 0] = g0
            grad[k, 1] = g1
            grad[k, 2] = g2
            grad[k, 3] = g3
        for i in range(3):
            acc = gN[i]
            for r in range(3):
                acc += HN[i, r] * dxN[r]
            gN_cur[i] = acc
        mu /= n_c
        # reduced gradient (adjoint pass): stationarity along the dynamics
        p0, p1, p2 = gN_cur[0], gN_cur[1], gN_cur[2]
        for k in range(n - 1, -1, -1):
            gu = grad[k, 3] + B[k, 0] * p0 + B[k, 1] * p1 + B[k, 2] * p2
            res_d = max(res_d, abs(gu))
            q0 = grad[k, 0] + A[k, 0, 0] * p0 + A[k, 1, 0] * p1 + A[k, 2, 0] * p2
            q1 = grad[k, 1] + A[k, 0, 1] * p0 + A[k, 1, 1] * p1 + A[k, 2, 1] * p2
            q2 = grad[k, 2] + A[k, 0, 2] * p0 + A[k, 1, 2] * p1 + A[k, 2, 2] * p2
            p0, p1, p2 = q0, q1, q2
        if res_p < tol * scale_p and res_d < tol * scale_d and mu < tol:
            status = 0
            break
        if mu < 1e-14:
            # nothing left to gain from the barrier: converged to round-off, or stuck
            status = 0 if (res_p < 1e2 * tol * scale_p and res_d < 1e2 * tol * scale_d) else 1
            break
        # --- condensed stage Hessians and factorisation --------------------------------------
        for k in range(n):
            # the 16 sums in registers (the same terms in the same order as through memory; spelled
            # out, since a loop over a small array would keep them in memory again)
            q00, q01, q02, q03 = H[k, 0, 0], H[k, 0, 1], H[k, 0, 2], H[k, 0, 3]
            q10, q11, q12, q13 = H[k, 1, 0], H[k, 1, 1], H[k, 1, 2], H[k, 1, 3]
            q20, q21, q22, q23 = H[k, 2, 0], H[k, 2, 1], H[k, 2, 2], H[k, 2, 3]
            q30, q31, q32, q33 = H[k, 3, 0], H[k, 3, 1], H[k, 3, 2], H[k, 3, 3]
            for j in range(m):
                if not act[k, j]:
                    continue
                if sft[k, j]:
                    Ds[k, j] = 1.0 / (R[k, j] + nu[k, j] / s[k, j])
                    Om[k, j] = 1.0 / (Ds[k, j] + t[k, j] / lam[k, j])
                else:
                    Ds[k, j] = 0.0
                    Om[k, j] = lam[k, j] / t[k, j]
                w = Om[k, j]
                j0, j1, j2, j3 = J[k, j, 0], J[k, j, 1], J[k, j, 2], J[k, j, 3]
                wi = w * j0
                q00 += wi * j0
                q01 += wi * j1
                q02 += wi * j2
                q03 += wi * j3
                wi = w * j1
                q10 += wi * j0
                q11 += wi * j1
                q12 += wi * j2
                q13 += wi * j3
                wi = w * j2
                q20 += wi * j0
                q21 += wi * j1
                q22 += wi * j2
                q23 += wi * j3
                wi = w * j3
                q30 += wi * j0
                q31 += wi * j1
                q32 += wi * j2
                q33 += wi * j3
            Qt[k, 0, 0], Qt[k, 0, 1], Qt[k, 0, 2], Qt[k, 0, 3] = q00, q01, q02, q03
            Qt[k, 1, 0], Qt[k, 1, 1], Qt[k, 1, 2], Qt[k, 1, 3] = q10, q11, q12, q13
            Qt[k, 2, 0], Qt[k, 2, 1], Qt[k, 2, 2], Qt[k, 2, 3] = q20, q21, q22, q23
            Qt[k, 3, 0], Qt[k, 3, 1], Qt[k, 3, 2], Qt[k, 3, 3] = q30, q31, q32, q33
        if not _riccati_factor(A, B, Qt, HN, P, Hux, Huu):
            status = 2 if it == 1 else 1
            break
        # --- predictor (affine) and corrector --------------------------------------------------
        alpha = 0.0
        sigma_mu = 0.0
        for phase in range(2):
            # right-hand sides: each row's complementarity residuals (affine, then corrected), the
            # eliminated slack terms e_s and b_t (kept for the step below), and the stage gradients
            for k in range(n):
                b0, b1, b2, b3 = grad[k, 0], grad[k, 1], grad[k, 2], grad[k, 3]  # the sums in registers
                for j in range(m):
                    if not act[k, j]:
                        continue
                    if phase == 0:
                        r_lam[k, j] = lam[k, j] * t[k, j]
                        r_nu[k, j] = nu[k, j] * s[k, j] if sft[k, j] else 0.0
                    else:
                        r_lam[k, j] = lam[k, j] * t[k, j] + dlam[k, j] * dt[k, j] - sigma_mu
                        if sft[k, j]:
                            r_nu[k, j] = nu[k, j] * s[k, j] + dnu[k, j] * ds[k, j] - sigma_mu
                    if sft[k, j]:
                        e_s = Ds[k, j] * (-r_s[k, j] - r_nu[k, j] / s[k, j])
                    else:
                        e_s = 0.0
                    bt = -r_t[k, j] - e_s - r_lam[k, j] / lam[k, j]
                    es_a[k, j] = e_s
                    bt_a[k, j] = bt
                    wb = Om[k, j] * bt
                    b0 -= wb * J[k, j, 0]
                    b1 -= wb * J[k, j, 1]
                    b2 -= wb * J[k, j, 2]
                    b3 -= wb * J[k, j, 3]
                qt[k, 0] = b0
                qt[k, 1] = b1
                qt[k, 2] = b2
                qt[k, 3] = b3
            _riccati_solve(A, B, Hux, Huu, qt, gN_cur, d_z, d_xN)
            for k in range(n):
                for j in range(m):
                    if not act[k, j]:
                        continue
                    dphi = 0.0
                    for r in range(4):
                        dphi += J[k, j, r] * d_z[k, r]
                    e_s = es_a[k, j]
                    dlam[k, j] = Om[k, j] * (bt_a[k, j] - dphi)
                    dt[k, j] = (-r_lam[k, j] - t[k, j] * dlam[k, j]) / lam[k, j]
                    if sft[k, j]:
                        ds[k, j] = Ds[k, j] * dlam[k, j] + e_s
                        dnu[k, j] = (-r_nu[k, j] - nu[k, j] * ds[k, j]) / s[k, j]
                    else:
                        ds[k, j] = 0.0
                        dnu[k, j] = 0.0
            frac = 1.0 if phase == 0 else 0.995
            alpha = _max_step(t, dt, lam, dlam, s, ds, nu, dnu, act, sft, frac)
            if phase == 0:
                mu_aff = 0.0
                for k in range(n):
                    for j in range(m):
                        if act[k, j]:
                            mu_aff += (lam[k, j] + alpha * dlam[k, j]) * (t[k, j] + alpha * dt[k, j])
                            if sft[k, j]:
                                mu_aff += (nu[k, j] + alpha * dnu[k, j]) * (s[k, j] + alpha * ds[k, j])
                mu_aff /= n_c
                sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
                sigma_mu = min(sigma, 1.0) * mu
        # --- step ------------------------------------------------------------------------------
        for k in range(n):
            for i in range(4):
                dz[k, i] += alpha * d_z[k, i]
            for j in range(m):
                if act[k, j]:
                    t[k, j] += alpha * dt[k, j]
                    lam[k, j] += alpha * dlam[k, j]
                    if sft[k, j]:
                        s[k, j] += alpha * ds[k, j]
                        nu[k, j] += alpha * dnu[k, j]
        for i in range(3):
            dxN[i] += alpha * d_xN[i]
        bad = False
        for k in range(n):
            for i in range(4):
                if not np.isfinite(dz[k, i]):
                    bad = True
        if bad:
            # keep the last finite iterate: a usable (not converged) step unless there is none
            for k in range(n):
                for i in range(4):
                    dz[k, i] = dz_good[k, i]
            for i in range(3):
                dxN[i] = dxN_good[i]
            status = 2 if it == 1 else 1
            break
        for k in range(n):
            for i in range(4):
                dz_good[k, i] = dz[k, i]
        for i in range(3):
            dxN_good[i] = dxN[i]
    sig_out = np.zeros((n, m))
    for k in range(n):
        for j in range(m):
            if sft[k, j]:
                sig_out[k, j] = s[k, j]
    return dz, dxN, lam, sig_out, status, it, mu
