"""Solvers for the MPC's NLP, all behind one small interface: ``solve(w0, lam0, p) → SolveResult``.

* :class:`SqpRiccati` — the default (``MPCConfig.solver = "sqp-riccati"``, see acc_mpc/config.py).
  A sequential-quadratic-programming loop of our own: CasADi evaluates the stage function mapped
  over the stages; the structured interior-point solver of :mod:`acc_mpc.riccati` solves each OCP-QP.
* :class:`SqpOsqp` — the same kind of SQP loop on the whole problem: CasADi evaluates
  the QP data (objective gradient and Hessian, constraint values and Jacobian) in one generated
  function; OSQP solves each QP directly (matrices updated in place, primal and dual warm start). The
  Hessian is that of the objective only: with positive speed and acceleration weights it is positive
  definite (acc_mpc/ocp.py), so no convexification is needed; the curvature of the two nonlinear
  constraint rows (power limit, braking distance) is left out, which costs iterations, not accuracy.
  ``max_iter=1`` is the real-time iteration (RTI) variant. The QPs may also go through ``qpsolvers``
  (same OSQP underneath) for comparison.
* :class:`NlpsolSolver` — CasADi ``nlpsol``: ipopt (the converged reference), fatrop with the OCP's
  stage structure, ``sqpmethod`` with a named QP solver.

Every result says whether it succeeded and why not (solver status strings are kept verbatim).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from acc_mpc.codegen import bind_buffer, compiled
from acc_mpc.ocp import OCP, discretisation
from acc_mpc.riccati import STATUS as RICCATI_STATUS
from acc_mpc.riccati import solve_ocp_qp

__all__ = ["NlpsolSolver", "SolveResult", "SqpOsqp", "make_solver"]


@dataclass
class SolveResult:
    """Outcome of one solve. ``w`` primal, ``lam_g`` constraint multipliers (solver's convention),
    ``f`` objective, ``success`` whether the solver reported a usable solution, ``status`` its words,
    ``iterations`` (SQP or interior-point iterations), ``solve_ms`` wall time."""

    w: np.ndarray
    lam_g: np.ndarray
    f: float
    success: bool
    status: str
    iterations: int
    solve_ms: float
    info: dict[str, float] = field(default_factory=dict)


def _csc(sparsity: ca.Sparsity, values: np.ndarray | None = None) -> sp.csc_matrix:
    colind, row = sparsity.get_ccs()
    data = np.ones(len(row)) if values is None else values
    return sp.csc_matrix(
        (data, np.asarray(row), np.asarray(colind)), shape=(sparsity.size1(), sparsity.size2())
    )


class SqpOsqp:
    """SQP on the OCP; each QP by OSQP directly (``qp='osqp'``), through qpsolvers (``'qpsolvers'``)
    or by a CasADi conic plugin (``qp='conic:<plugin>'``, e.g. ``conic:piqp``).

    Parameters
    ----------
    ocp
        The problem.
    max_iter
        SQP iterations per solve (1 = real-time iteration).
    tol
        Stop when the ∞-norm of the step is below this.
    time_limit_ms
        Stop (status ``timeout``) when the next iteration would end after this wall time.
    eps
        QP tolerances (OSQP absolute and relative).
    hessian
        ``"exact"``: the objective's own Hessian (convex in the epigraph form; in the smooth form it
        may be indefinite and the QP solver may refuse it).
    proximal
        ``δ`` of a proximal term ``δ/2·‖d‖²`` added to each QP (regularises the directions the
        objective does not curve; the SQP's fixed point is unchanged).
    """

    def __init__(
        self,
        ocp: OCP,
        max_iter: int = 8,
        tol: float = 1e-4,
        time_limit_ms: float | None = None,
        qp: str = "osqp",
        eps: float = 1e-6,
        hessian: str = "exact",
        proximal: float = 1e-4,
        polish: bool = False,
        qp_fallback: str | None = "piqp",
    ) -> None:
        if qp not in ("osqp", "qpsolvers") and not qp.startswith("conic:"):
            raise ValueError(f"SqpOsqp: qp must be 'osqp', 'qpsolvers' or 'conic:<plugin>', got {qp!r}")
        self.ocp = ocp
        self.max_iter = max_iter
        self.tol = tol
        self.time_limit_ms = time_limit_ms
        self.qp = qp
        self.polish = polish
        self.qp_fallback = qp_fallback
        kind = "rti" if max_iter == 1 else "sqp"
        self.name = f"{kind}-" + (qp.split(":", 1)[1] if qp.startswith("conic:") else qp)
        w, p = ocp.w, ocp.p
        if hessian != "exact":
            raise ValueError(f"SqpOsqp: hessian must be 'exact', got {hessian!r}")
        # the objective's Hessian: convex in the epigraph form (the bilinear wheel power sits in rows)
        hess = ca.hessian(ocp.f, w)[0]
        if proximal > 0:
            hess = hess + proximal * ca.SX.eye(ocp.n_w)
        grad = ca.gradient(ocp.f, w)
        jac = ca.jacobian(ocp.g, w)
        self._eps = eps
        self._solver = None
        self._plan_idx = None
        self.fallback_count = 0
        if qp.startswith("conic:"):
            self._build_conic(qp.split(":", 1)[1], hess, grad, jac)
            return
        bounded = np.flatnonzero(np.isfinite(ocp.lbx) | np.isfinite(ocp.ubx))
        self._bounded = bounded
        sel = ca.DM(
            ca.Sparsity.triplet(len(bounded), ocp.n_w, list(range(len(bounded))), bounded.tolist()),
            np.ones(len(bounded)),
        )
        a_expr = ca.vertcat(jac, ca.mtimes(sel, ca.SX.eye(ocp.n_w)))
        self._hess_full = hess
        hess = ca.triu(hess)
        self._a_sp = a_expr.sparsity()
        self._h_sp = hess.sparsity()
        # One dense output [f, ∇f, g, A nonzeros, H nonzeros], evaluated through CasADi's buffer
        # interface on NumPy arrays (no DM conversions: 0.07 ms instead of 0.4 ms per call).
        self._data = ca.Function(
            "qp_data",
            [w, p],
            [ca.vertcat(ocp.f, grad, ocp.g, ca.vertcat(*a_expr.nonzeros()), ca.vertcat(*hess.nonzeros()))],
        )
        sizes = [1, ocp.n_w, ocp.n_g, self._a_sp.nnz(), self._h_sp.nnz()]
        self._cuts = np.cumsum([0, *sizes])
        self._w_buf = np.zeros(ocp.n_w)
        self._p_buf = np.zeros(ocp.p_size)
        self._out_buf = np.zeros(int(self._cuts[-1]))
        self._buffer, self._evaluate = bind_buffer(self._data, [self._w_buf, self._p_buf], self._out_buf)
        self._lbx_b = ocp.lbx[bounded]
        self._ubx_b = ocp.ubx[bounded]
        self._n_rows = ocp.n_g + len(bounded)
        # indices of the states and commands: convergence is judged on them (slacks and powers at a
        # kink may keep moving by the QP tolerance without changing the plan)
        self._plan_idx = np.concatenate([ocp.index.x.reshape(-1), ocp.index.u])
        self._fallback_qp = None
        self._grad, self._jac = grad, jac

    # --- CasADi conic: one generated function per SQP iteration (data, QP, step) ---------------
    def _build_conic(self, plugin: str, hess, grad, jac) -> None:
        ocp = self.ocp
        opts: dict = {"error_on_fail": True}
        if plugin == "hpipm":
            st = ocp.structure
            opts.update(
                {"N": st["N"], "nx": st["nx"], "nu": st["nu"], "ng": st["ng"], "hpipm": {"mode": "robust"}}
            )
        elif plugin == "qpoases":
            opts.update({"printLevel": "none", "sparse": True})
        elif plugin == "piqp":
            opts["piqp"] = {"verbose": False}
        elif plugin == "osqp":
            opts.update(
                {"osqp": {"verbose": False, "eps_abs": self._eps, "eps_rel": self._eps, "max_iter": 4000}}
            )
            opts.update({"warm_start_primal": True, "warm_start_dual": True})
        data = ca.Function("qp_data", [ocp.w, ocp.p], [ocp.f, grad, ocp.g, jac, hess])
        qp = ca.conic("qp", plugin, {"h": hess.sparsity(), "a": jac.sparsity()}, opts)
        w = ca.MX.sym("w", ocp.n_w)
        p = ca.MX.sym("p", ocp.p_size)
        lam_a = ca.MX.sym("lam_a", ocp.n_g)
        lam_x = ca.MX.sym("lam_x", ocp.n_w)
        f, g_f, g, j, h = data(w, p)
        sol = qp(
            h=h,
            g=g_f,
            a=j,
            lba=ca.DM(ocp.lbg) - g,
            uba=ca.DM(ocp.ubg) - g,
            lbx=ca.DM(ocp.lbx) - w,
            ubx=ca.DM(ocp.ubx) - w,
            lam_a0=lam_a,
            lam_x0=lam_x,
        )
        self._step = ca.Function("sqp_step", [w, p, lam_a, lam_x], [sol["x"], sol["lam_a"], sol["lam_x"], f])
        self._n_rows = ocp.n_g + ocp.n_w

    def _eval(self, w: np.ndarray, p: np.ndarray):
        self._w_buf[:] = w
        self._p_buf[:] = p
        self._evaluate()
        o, c = self._out_buf, self._cuts
        return (
            float(o[0]),
            o[c[1] : c[2]].copy(),
            o[c[2] : c[3]].copy(),
            o[c[3] : c[4]].copy(),
            o[c[4] : c[5]].copy(),
        )

    def _setup(self, hx: np.ndarray, q: np.ndarray, ax: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        import osqp

        self._solver = osqp.OSQP()
        self._solver.setup(
            P=_csc(self._h_sp, hx),
            q=q,
            A=_csc(self._a_sp, ax),
            l=lo,
            u=hi,
            verbose=False,
            eps_abs=self._eps,
            eps_rel=self._eps,
            max_iter=4000,
            polishing=self.polish,
            warm_starting=True,
            adaptive_rho=True,
        )

    def _solve_qp(self, w, p, y0):
        """One QP at ``w``; returns ``(step, duals, ok, status, qp_iterations)``."""
        if self.qp.startswith("conic:"):
            n_g = self.ocp.n_g
            try:
                d, la, lx, _ = self._step(w, p, y0[:n_g], y0[n_g:])
            except RuntimeError as exc:  # error_on_fail: the QP solver did not succeed
                msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
                return None, None, False, f"{self.qp}: {msg}", 0
            d = np.asarray(d).ravel()
            y = np.concatenate([np.asarray(la).ravel(), np.asarray(lx).ravel()])
            ok = bool(np.all(np.isfinite(d)) and np.all(np.isfinite(y)))
            return d, y, ok, f"{self.qp}: solved" if ok else f"{self.qp}: non-finite", 0
        _, grad, g, ax, hx = self._eval(w, p)
        lo = np.concatenate([self.ocp.lbg - g, self._lbx_b - w[self._bounded]])
        hi = np.concatenate([self.ocp.ubg - g, self._ubx_b - w[self._bounded]])
        if self.qp == "qpsolvers":
            return self._solve_qp_qpsolvers(hx, grad, ax, lo, hi)
        import osqp

        if self._solver is None:
            self._setup(hx, grad, ax, lo, hi)
        else:
            self._solver.update(q=grad, l=lo, u=hi, Px=hx, Ax=ax)
        self._solver.warm_start(x=np.zeros(self.ocp.n_w), y=y0)
        res = self._solver.solve()
        status = res.info.status
        ok = res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        if ok and not (np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.y))):
            ok, status = False, "non-finite QP solution"
        if not ok and self.qp_fallback:
            # OSQP (first-order) can stall on a cold or badly conditioned QP: solve this one with an
            # interior-point QP solver instead, and report that it happened.
            d, y, ok2, status2 = self._solve_fallback(w, p, lo, hi)
            if ok2:
                self.fallback_count += 1
                return d, y, True, f"osqp: {status} → {status2}", int(res.info.iter)
        return res.x, res.y, ok, f"osqp: {status}", int(res.info.iter)

    def _solve_fallback(self, w, p, lo, hi):
        """The same QP by a CasADi conic plugin (``qp_fallback``): ``(step, duals, ok, status)``."""
        ocp = self.ocp
        n_w, n_g = ocp.n_w, ocp.n_g
        if self._fallback_qp is None:
            opts: dict = {"error_on_fail": False}
            if self.qp_fallback == "piqp":
                opts["piqp"] = {"verbose": False}
            self._fallback_data = ca.Function(
                "qp_data_dm", [ocp.w, ocp.p], [self._hess_full, self._grad, self._jac]
            )
            self._fallback_qp = ca.conic(
                "qp_fallback",
                self.qp_fallback,
                {"h": self._hess_full.sparsity(), "a": self._jac.sparsity()},
                opts,
            )
        hmat, grad, jac = self._fallback_data(w, p)
        lbx = np.full(n_w, -np.inf)
        ubx = np.full(n_w, np.inf)
        lbx[self._bounded] = lo[n_g:]
        ubx[self._bounded] = hi[n_g:]
        sol = self._fallback_qp(h=hmat, g=grad, a=jac, lba=lo[:n_g], uba=hi[:n_g], lbx=lbx, ubx=ubx)
        stats = self._fallback_qp.stats()
        d = np.asarray(sol["x"]).ravel()
        lam_x = np.asarray(sol["lam_x"]).ravel()
        y = np.concatenate([np.asarray(sol["lam_a"]).ravel(), lam_x[self._bounded]])
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(d))
        return d, y, ok, f"{self.qp_fallback}: {stats.get('return_status', '')}"

    def _solve_qp_qpsolvers(self, hx, q, ax, lo, hi):
        import qpsolvers

        hu = _csc(self._h_sp, hx)
        pmat = (hu + sp.triu(hu, k=1).T).tocsc()
        amat = _csc(self._a_sp, ax).tocsr()
        eq = np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) < 1e-12)
        up = ~eq & np.isfinite(hi)
        dn = ~eq & np.isfinite(lo)
        g_mat = sp.vstack([amat[up], -amat[dn]]).tocsc()
        h_vec = np.concatenate([hi[up], -lo[dn]])
        x = qpsolvers.solve_qp(
            pmat,
            q,
            G=g_mat,
            h=h_vec,
            A=amat[eq].tocsc(),
            b=lo[eq],
            solver="osqp",
            eps_abs=self._eps,
            eps_rel=self._eps,
            verbose=False,
        )
        if x is None or not np.all(np.isfinite(x)):
            return None, None, False, "qpsolvers: no solution", 0
        return x, np.zeros(self._n_rows), True, "qpsolvers: solved", 0

    def solve(self, w0: np.ndarray, lam0: np.ndarray | None, p: np.ndarray) -> SolveResult:
        """Solve from the guess ``w0`` and the QP duals ``lam0`` of the previous solve (None: zeros)."""
        t0 = time.perf_counter()
        w = np.array(w0, dtype=float)
        y = np.zeros(self._n_rows) if lam0 is None or len(lam0) != self._n_rows else np.asarray(lam0)
        status, ok, it, qp_iters = "max_iter", True, 0, 0
        converged = False
        step_norm = math.inf
        for it in range(1, self.max_iter + 1):
            d, y_new, qp_ok, qp_status, n_qp = self._solve_qp(w, p, y)
            qp_iters += n_qp
            if not qp_ok:
                ok, status = False, qp_status
                break
            w = w + d
            y = y_new
            step_norm = (
                float(np.max(np.abs(d[self._plan_idx])))
                if self._plan_idx is not None
                else float(np.max(np.abs(d)))
            )
            if step_norm < self.tol:
                converged, status = True, "converged"
                break
            elapsed = (time.perf_counter() - t0) * 1e3
            if self.time_limit_ms is not None and elapsed * (it + 1) / it > self.time_limit_ms:
                status = "stopped early (time limit)"
                break
        f = float(self.ocp.functions["f"](w, p)) if ok else math.nan
        ms = (time.perf_counter() - t0) * 1e3
        if self.time_limit_ms is not None and ms > self.time_limit_ms:
            ok, status = False, f"timeout ({ms:.1f} ms > {self.time_limit_ms:.1f} ms)"
        # Not converged within max_iter is still usable: every iterate satisfies the linear rows
        # (to the QP tolerance) and the soft constraints absorb what is left; the caller checks the
        # plan's safety.
        return SolveResult(
            w=w,
            lam_g=y,
            f=f,
            success=ok,
            status=status,
            iterations=it,
            solve_ms=ms,
            info={"converged": float(converged), "step_norm": step_norm, "qp_iterations": float(qp_iters)},
        )


class NlpsolSolver:
    """A CasADi ``nlpsol`` solver of the OCP: ``plugin`` in ipopt, fatrop, sqpmethod (``qpsol``
    names the QP solver of sqpmethod)."""

    def __init__(
        self,
        ocp: OCP,
        plugin: str,
        qpsol: str | None = None,
        tol: float = 1e-8,
        max_iter: int = 200,
        time_limit_ms: float | None = None,
        warm_start: bool = True,
    ) -> None:
        self.ocp = ocp
        self.plugin = plugin
        self.name = plugin if qpsol is None else f"{plugin}-{qpsol}"
        self.time_limit_ms = time_limit_ms
        opts: dict = {"print_time": False, "error_on_fail": False}
        if plugin == "ipopt":
            ip = {
                "print_level": 0,
                "sb": "yes",
                "tol": tol,
                "acceptable_tol": 10 * tol,
                "max_iter": max_iter,
                "mu_strategy": "adaptive",
            }
            if warm_start:
                ip.update(
                    {
                        "warm_start_init_point": "yes",
                        "warm_start_bound_push": 1e-6,
                        "warm_start_mult_bound_push": 1e-6,
                        "mu_init": 1e-3,
                    }
                )
            if time_limit_ms is not None:
                ip["max_wall_time"] = time_limit_ms / 1e3
            opts["ipopt"] = ip
        elif plugin == "fatrop":
            opts.update(
                {
                    "structure_detection": "manual",
                    "equality": ocp.equality.tolist(),
                    **ocp.structure,
                    "fatrop": {"print_level": 0, "tol": tol, "max_iter": max_iter, "mu_init": 1e-2},
                }
            )
        elif plugin == "sqpmethod":
            if qpsol is None:
                raise ValueError("NlpsolSolver: sqpmethod needs qpsol")
            qopts: dict = {"error_on_fail": False}
            if qpsol == "osqp":
                qopts["osqp"] = {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 4000}
                qopts["warm_start_primal"] = True
                qopts["warm_start_dual"] = True
            elif qpsol == "qpoases":
                qopts.update({"printLevel": "none", "sparse": True})
            elif qpsol == "hpipm":
                qopts.update(
                    {
                        "N": ocp.structure["N"],
                        "nx": ocp.structure["nx"],
                        "nu": ocp.structure["nu"],
                        "ng": ocp.structure["ng"],
                        "hpipm": {"warm_start": True, "mode": "robust"},
                    }
                )
            elif qpsol == "piqp":
                qopts["piqp"] = {"verbose": False}
            elif qpsol == "proxqp":
                qopts["proxqp"] = {"eps_abs": 1e-7}
            opts.update(
                {
                    "qpsol": qpsol,
                    "qpsol_options": qopts,
                    "hessian_approximation": "exact",
                    "convexify_strategy": "regularize",
                    "max_iter": max_iter,
                    "tol_pr": 1e-6,
                    "tol_du": 1e-6,
                    "print_header": False,
                    "print_iteration": False,
                    "print_status": False,
                }
            )
        else:
            raise ValueError(f"NlpsolSolver: unknown plugin {plugin!r}")
        self._solver = ca.nlpsol("mpc_" + self.name.replace("-", "_"), plugin, ocp.nlp, opts)
        self._lam_x = None

    def solve(self, w0: np.ndarray, lam0: np.ndarray | None, p: np.ndarray) -> SolveResult:
        t0 = time.perf_counter()
        args = {
            "x0": w0,
            "p": p,
            "lbx": self.ocp.lbx,
            "ubx": self.ocp.ubx,
            "lbg": self.ocp.lbg,
            "ubg": self.ocp.ubg,
        }
        if lam0 is not None and len(lam0) == self.ocp.n_g:
            args["lam_g0"] = lam0
            if self._lam_x is not None:
                args["lam_x0"] = self._lam_x
        try:
            sol = self._solver(**args)
            stats = self._solver.stats()
        except RuntimeError as exc:  # CasADi raises on evaluation errors (NaN in a function)
            ms = (time.perf_counter() - t0) * 1e3
            return SolveResult(
                np.asarray(w0), np.zeros(self.ocp.n_g), math.nan, False, f"error: {exc}", 0, ms
            )
        ms = (time.perf_counter() - t0) * 1e3
        w = np.asarray(sol["x"]).ravel()
        lam = np.asarray(sol["lam_g"]).ravel()
        self._lam_x = np.asarray(sol["lam_x"]).ravel()
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(w))
        status = str(stats.get("return_status", "unknown"))
        if self.time_limit_ms is not None and ms > self.time_limit_ms:
            ok, status = False, f"timeout ({ms:.1f} ms > {self.time_limit_ms:.1f} ms)"
        it = int(stats.get("iter_count", stats.get("n_iter", 0)) or 0)
        return SolveResult(w, lam, float(sol["f"]), ok, status, it, ms)


def make_solver(
    ocp: OCP, name: str, max_iter: int = 8, tol: float = 1e-4, time_limit_ms: float | None = None
):
    """The solver ``name`` (one of :data:`acc_mpc.config.SOLVER_NAMES`) for ``ocp``."""
    if name == "sqp-riccati":
        return SqpRiccati(ocp, max_iter=max_iter, tol=tol, time_limit_ms=time_limit_ms)
    if name == "rti-riccati":
        return SqpRiccati(ocp, max_iter=1, tol=tol, time_limit_ms=time_limit_ms)
    if name == "sqp-osqp":
        return SqpOsqp(ocp, max_iter=max_iter, tol=tol, time_limit_ms=time_limit_ms)
    if name == "rti-osqp":
        return SqpOsqp(ocp, max_iter=1, tol=tol, time_limit_ms=time_limit_ms)
    if name == "sqp-qpsolvers":
        return SqpOsqp(ocp, max_iter=max_iter, tol=tol, time_limit_ms=time_limit_ms, qp="qpsolvers")
    if name == "ipopt":
        return NlpsolSolver(ocp, "ipopt", time_limit_ms=time_limit_ms)
    if name == "fatrop":
        return NlpsolSolver(ocp, "fatrop", time_limit_ms=time_limit_ms)
    if name.startswith("sqp-") or name.startswith("rti-"):
        qp = name.split("-", 1)[1]
        return SqpOsqp(
            ocp,
            max_iter=1 if name.startswith("rti-") else max_iter,
            tol=tol,
            time_limit_ms=time_limit_ms,
            qp=f"conic:{qp}",
        )
    if name.startswith("sqpmethod-"):
        return NlpsolSolver(
            ocp, "sqpmethod", qpsol=name.split("-", 1)[1], max_iter=50, time_limit_ms=time_limit_ms
        )
    raise ValueError(f"unknown solver {name!r}")


class SqpRiccati:
    """SQP with the structured interior-point QP solver of :mod:`acc_mpc.riccati` (the default).

    Each iteration evaluates the stage function (CasADi, mapped over the stages, through the buffer
    interface) at the current plan, linearises the rows, and solves the OCP-QP; the step is taken
    in full (the dynamics are linear, so every iterate keeps them exactly). The Hessian is that of
    the smooth cost (convex) plus ``proximal``·I; the curvature of the nonlinear rows (wheel power,
    power limit, braking distance) is left out, which costs iterations, not accuracy.

    Parameters
    ----------
    ocp
        The problem (epigraph fuel form).
    max_iter
        SQP iterations per solve (1 = real-time iteration).
    tol
        Stop when the largest command change of a step is below this (m/s²).
    qp_tol, qp_max_iter
        Tolerance and iteration limit of each QP.
    """

    def __init__(
        self,
        ocp: OCP,
        max_iter: int = 3,
        tol: float = 1e-4,
        time_limit_ms: float | None = None,
        qp_tol: float = 1e-7,
        qp_max_iter: int = 60,
        proximal: float = 1e-6,
    ) -> None:
        if ocp.smooth_fuel:
            raise ValueError("SqpRiccati needs MPCConfig.fuel_form='epigraph'")
        self._qp = solve_ocp_qp
        self.ocp = ocp
        self.max_iter = max_iter
        self.tol = tol
        self.time_limit_ms = time_limit_ms
        self.qp_tol = qp_tol
        self.qp_max_iter = qp_max_iter
        self.proximal = proximal
        self._prox_u, self._prox_x = proximal * np.eye(4), proximal * np.eye(3)  # per-iteration terms
        self.name = "rti-riccati" if max_iter == 1 else "sqp-riccati"
        self.needs_slack_guess = False
        n = ocp.config.n_steps
        nps = ocp.stage_layout.size
        self._n, self._nps = n, nps
        self._z = np.zeros((4, n), order="F")
        self._pm = np.zeros((nps, n), order="F")
        self._out = np.zeros((ocp.n_stage_out, n), order="F")
        # the stage function as compiled C where a compiler is available (the same numbers: codegen.py)
        self._stage_fn = compiled(ocp.stage_function)  # kept: the buffer evaluates it
        self._buffer, self._evaluate = bind_buffer(self._stage_fn, [self._z, self._pm], self._out)
        m = ocp.rows.m
        self._m = m
        sl = ocp.stage_outputs
        self._sl = sl
        self._soft = ocp.rows.soft.copy()
        a_list, b_list = [], []
        for h in ocp.steps:
            a_mat, b_vec = discretisation(float(h), ocp.tau)
            a_list.append(a_mat)
            b_list.append(b_vec)
        self._A = np.ascontiguousarray(np.array(a_list))
        self._B = np.ascontiguousarray(np.array(b_list))
        # compile the numba kernel now (cached on disk), not in the first control cycle
        self._warmup()

    def _warmup(self) -> None:
        n, m = self._n, self._m
        H = np.tile(np.eye(4), (n, 1, 1))
        self._qp(
            self._A,
            self._B,
            H,
            np.zeros((n, 4)),
            np.eye(3),
            np.zeros(3),
            np.ones((n, m)),
            np.zeros((n, m, 4)),
            np.ones((n, m)),
            np.ones((n, m)),
            self._soft,
            np.ones((n, m)),
            1e-6,
            5,
        )

    def _stage_data(self, xs: np.ndarray, u: np.ndarray):
        self._z[:3, :] = xs[:-1].T
        self._z[3, :] = u
        self._evaluate()
        return self._out

    def _objective_and_rows(self, xs, u, v_ref: float, w_term: float) -> tuple[float, np.ndarray]:
        """The NLP objective at the plan (slacks at their optimal values, g) and the rows (N, m)."""
        out = self._stage_data(xs, u)
        sl = self._sl
        rows = out[sl["rows"], :]
        act = out[sl["active"], :] > 0.5
        sig = np.where(self._soft[:, None] & act, np.maximum(-rows, 0.0), 0.0)
        soft_cost = (out[sl["rho"], :] * sig + 0.5 * out[sl["R"], :] * sig * sig).sum()
        dvn = xs[-1, 1] - v_ref
        f = float(out[sl["cost"], :].sum() + soft_cost + w_term * dvn * dvn)
        return f, rows.T.copy()

    def solve(self, w0: np.ndarray, lam0: np.ndarray | None, p: np.ndarray) -> SolveResult:
        """Solve from the primal guess ``w0`` (NLP layout); ``lam0`` is not used (each QP starts its
        interior point afresh)."""
        t0 = time.perf_counter()
        ocp = self.ocp
        n, nps = self._n, self._nps
        self._pm[:, :] = p[: nps * n].reshape(nps, n, order="F")
        v_ref, w_term = float(p[nps * n]), float(p[nps * n + 1])
        x0 = np.asarray(p[nps * n + 2 : nps * n + 5], dtype=float)
        u = np.array(w0[ocp.index.u], dtype=float)
        xs = ocp.rollout(x0, u)
        sl = self._sl
        status, ok, it, qp_iters = "max_iter", True, 0, 0
        converged = False
        step_norm = math.inf
        lam = None
        HN = np.zeros((3, 3))
        for it in range(1, self.max_iter + 1):
            out = self._stage_data(xs, u)
            H = np.ascontiguousarray(out[sl["hess"], :].T.reshape(n, 4, 4))
            H += self._prox_u
            g = np.ascontiguousarray(out[sl["grad"], :].T)
            c0 = np.ascontiguousarray(out[sl["rows"], :].T)
            J = np.ascontiguousarray(out[sl["jac"], :].T.reshape(n, self._m, 4))
            rho = np.ascontiguousarray(out[sl["rho"], :].T)
            big_r = np.ascontiguousarray(out[sl["R"], :].T)
            active = np.ascontiguousarray(out[sl["active"], :].T)
            HN[:, :] = self._prox_x
            HN[1, 1] += 2.0 * w_term
            gN = np.array([0.0, 2.0 * w_term * (xs[-1, 1] - v_ref), 0.0])
            dz, _dxN, lam, _sigma, qst, qit, _mu = self._qp(
                self._A,
                self._B,
                H,
                g,
                HN,
                gN,
                c0,
                J,
                rho,
                big_r,
                self._soft,
                active,
                self.qp_tol,
                self.qp_max_iter,
            )
            qp_iters += int(qit)
            if qst == 2 or not np.isfinite(dz).all():
                ok, status = False, f"riccati QP: {riccati_status(int(qst))}"
                break
            u = u + dz[:, 3]
            xs = ocp.rollout(x0, u)
            step_norm = float(np.abs(dz[:, 3]).max())
            if step_norm < self.tol:
                converged, status = True, "converged"
                break
            elapsed = (time.perf_counter() - t0) * 1e3
            if self.time_limit_ms is not None and elapsed * (it + 1) / it > self.time_limit_ms:
                status = "stopped early (time limit)"
                break
        if ok:
            f, rows = self._objective_and_rows(xs, u, v_ref, w_term)
            w = ocp.primal_from_plan(xs, u, None, rows=rows)
        else:
            f, w = math.nan, np.asarray(w0, dtype=float)
        ms = (time.perf_counter() - t0) * 1e3
        if self.time_limit_ms is not None and ms > self.time_limit_ms:
            ok, status = False, f"timeout ({ms:.1f} ms > {self.time_limit_ms:.1f} ms)"
        return SolveResult(
            w=w,
            lam_g=lam.reshape(-1) if lam is not None else np.zeros(0),
            f=f,
            success=bool(ok),
            status=status,
            iterations=it,
            solve_ms=ms,
            info={"converged": float(converged), "step_norm": step_norm, "qp_iterations": float(qp_iters)},
        )


def riccati_status(code: int) -> str:
    return RICCATI_STATUS.get(code, f"status {code}")
