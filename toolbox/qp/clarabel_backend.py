"""The reference backend: clarabel (interior point) called directly through its Python API.

The problem ``lba ≤ A x ≤ uba, lbx ≤ x ≤ ubx`` is written in clarabel's form ``A' x + s = b,
s ∈ K`` once, with a fixed sparsity: equality rows go to the zero cone, each finite side of the
other rows and bounds to the non-negative cone. Each step only **updates** the data (``q``, the
values of ``A'`` and ``b``) with presolve off, as clarabel requires for updates.

An interior-point solution is accurate in the objective but not in the directions the objective
hardly sees (the tilt QP has N Hessian eigenvalues equal to the jerk weight), so the answer is
**polished on its active set**: the equality-constrained QP of the rows clarabel reports active is
solved exactly (KKT system) and kept when it is feasible and its multipliers have the right sign.
"""

from __future__ import annotations

import clarabel
import numpy as np
from scipy import sparse

from toolbox.model.config import SolverConfig
from toolbox.qp.backend import QpResult, max_violation
from toolbox.qp.definition import CondensedQp


class ClarabelBackend:
    """clarabel with data updates and active-set polishing."""

    name = "clarabel"

    _polish_steps = 200
    """Most active-set steps of one polish (a row added or dropped per step; the loop stops at the first
    verified point)."""

    def __init__(self, qp: CondensedQp, cfg: SolverConfig, polish: bool = True):
        self.qp = qp
        self.cfg = cfg
        self.polish = polish
        n, m = qp.n_x, qp.n_g
        sp = qp.A_sparsity
        rows_a = np.array(sp.row(), dtype=int)
        cols_a = np.array(sp.get_col(), dtype=int)
        nnz = len(rows_a)
        eq = qp.is_equality
        ub_rows = np.where(qp.has_ub & ~eq)[0]
        lb_rows = np.where(qp.has_lb & ~eq)[0]
        eq_rows = np.where(eq)[0]
        ubx_idx = np.where(qp.has_ubx)[0]
        lbx_idx = np.where(qp.has_lbx)[0]
        # blocks of the stacked matrix: (source rows of A or bound indices, sign)
        trip_r, trip_c, trip_src, trip_sign = [], [], [], []
        r0 = 0
        for rows, sign in ((eq_rows, 1.0), (ub_rows, 1.0), (lb_rows, -1.0)):
            pos = -np.ones(m, dtype=int)
            pos[rows] = np.arange(len(rows))
            sel = np.isin(rows_a, rows)
            trip_r.append(r0 + pos[rows_a[sel]])
            trip_c.append(cols_a[sel])
            trip_src.append(np.where(sel)[0])
            trip_sign.append(np.full(sel.sum(), sign))
            r0 += len(rows)
        for idx, sign in ((ubx_idx, 1.0), (lbx_idx, -1.0)):
            trip_r.append(r0 + np.arange(len(idx)))
            trip_c.append(idx)
            trip_src.append(np.full(len(idx), nnz))  # the constant 1 appended to the values
            trip_sign.append(np.full(len(idx), sign))
            r0 += len(idx)
        r, c = np.concatenate(trip_r), np.concatenate(trip_c)
        src, sign = np.concatenate(trip_src), np.concatenate(trip_sign)
        # CSC order of the stacked matrix, so that update(A=values) maps one-to-one
        order = np.lexsort((r, c))
        self._src, self._sign = src[order], sign[order]
        self._shape = (r0, n)
        self._r, self._c = r[order], c[order]
        self._blocks = (eq_rows, ub_rows, lb_rows, ubx_idx, lbx_idx)
        self._n_eq = len(eq_rows)
        P = sparse.triu(sparse.csc_matrix(qp.H)).tocsc()
        self._P = P
        self._solver = None
        self._cones = [clarabel.ZeroConeT(len(eq_rows))] if len(eq_rows) else []
        self._cones.append(clarabel.NonnegativeConeT(r0 - len(eq_rows)))
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False
        s.input_sparse_dropzeros = False
        s.max_iter = min(cfg.max_iterations, 500)
        s.tol_gap_abs = 1e-10
        # relative gap: the condensed tilt objective is a large negative number (its constant, the
        # unstable mode's growth over the horizon, is dropped) whose optimum differs from the true
        # objective's (≈ 10) by 1e10–1e13; 1e-10 of it left plans off by 5e-2 rad at N·T = 3.2 s
        s.tol_gap_rel = 1e-14
        s.tol_feas = 1e-10
        s.tol_ktratio = 1e-8
        self._settings = s

    def _stack(self, A_nz, lba, uba, lbx, ubx):
        vals = np.append(A_nz, 1.0)[self._src] * self._sign
        eq_rows, ub_rows, lb_rows, ubx_idx, lbx_idx = self._blocks
        b = np.concatenate([uba[eq_rows], uba[ub_rows], -lba[lb_rows], ubx[ubx_idx], -lbx[lbx_idx]])
        return vals, b

    def solve(self, p: np.ndarray) -> QpResult:
        qp = self.qp
        q, A, lba, uba, lbx, ubx = (v for v in qp.qp_data(p))
        q = q.full().ravel()
        A_nz = np.array(A.nonzeros())
        lba, uba = lba.full().ravel(), uba.full().ravel()
        lbx, ubx = lbx.full().ravel(), ubx.full().ravel()
        vals, b = self._stack(A_nz, lba, uba, lbx, ubx)
        try:
            if self._solver is None:
                Amat = sparse.csc_matrix((vals, (self._r, self._c)), shape=self._shape)
                Amat.sort_indices()
                self._solver = clarabel.DefaultSolver(self._P, q, Amat, b, self._cones, self._settings)
            else:
                self._solver.update(q=q, A=vals, b=b)
            sol = self._solver.solve()
        except Exception:  # clarabel raises on malformed data (e.g. NaN): a failed solve, not a crash
            self._solver = None
            return QpResult(None, None, "failed", np.inf)
        status = str(sol.status)
        x = np.array(sol.x)
        A_dense = np.zeros((qp.n_g, qp.n_x))
        sp = qp.A_sparsity
        A_dense[np.array(sp.row()), np.array(sp.get_col())] = A_nz
        verified = False
        if self.polish and status != "PrimalInfeasible" and np.all(np.isfinite(x)):
            args = (x, np.array(sol.z), np.array(sol.s), q, A_dense, lba, uba, lbx, ubx)
            x_pol, verified = self._polish(*args)
            if not verified:
                x_pol, verified = self._polish_swap(*args)
            if verified:
                x = x_pol
        if status in ("Solved", "AlmostSolved") or verified:
            # a polished point that passes the KKT checks is the optimum whatever clarabel's own status
            # (it may stop at InsufficientProgress or its iteration limit just short of its tolerance)
            result = "optimal"
        elif "Infeasible" in status:
            result = "infeasible"
        elif "MaxIter" in status or "MaxTime" in status:
            result = "max_iterations"
        else:
            result = "numerical_error"
        viol = max_violation(x, A_dense, lba, uba, lbx, ubx) if np.all(np.isfinite(x)) else np.inf
        traj = qp.outputs(x[: qp.n_decision], p).full().ravel()
        return QpResult(x, traj, result, viol, int(sol.iterations))

    def _inequalities(self, A, lba, uba, lbx, ubx) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The QP's constraints as ``S · x ≤ e`` (every one-sided row and bound, sign folded in) and
        ``C_eq · x = d_eq``."""
        eq_rows, ub_rows, lb_rows, ubx_idx, lbx_idx = self._blocks
        n = self.qp.n_x
        eye = np.eye(n)
        # every inequality as  sign · (row · x) ≤ sign · bound  ⇔  g_i(x) = S_i · x − e_i ≤ 0
        rows = np.vstack([A[ub_rows], A[lb_rows], eye[ubx_idx], eye[lbx_idx]]).reshape(-1, n)
        bounds = np.concatenate([uba[ub_rows], lba[lb_rows], ubx[ubx_idx], lbx[lbx_idx]])
        signs = np.concatenate(
            [np.ones(len(ub_rows)), -np.ones(len(lb_rows)), np.ones(len(ubx_idx)), -np.ones(len(lbx_idx))]
        )
        return rows * signs[:, None], bounds * signs, A[eq_rows], uba[eq_rows]

    def _working_set_kkt(self, q, C_eq, d_eq, S_active, e_active) -> np.ndarray | None:
        """``(x, multipliers)`` of ``min ½ xᵀHx + qᵀx`` with the equalities and the working set's rows
        held as equalities (one KKT solve); None if the KKT matrix is singular."""
        C = np.vstack([C_eq, S_active])
        m = C.shape[0]
        K = np.block([[self.qp.H, C.T], [C, np.zeros((m, m))]])
        try:
            return np.linalg.solve(K, np.concatenate([-q, d_eq, e_active]))
        except np.linalg.LinAlgError:
            return None

    def _polish(self, x, z, s, q, A, lba, uba, lbx, ubx) -> tuple[np.ndarray, bool]:
        """Exact solution by a primal active-set method started at clarabel's point (kept only if it
        checks out).

        The initial working set is the rows whose dual exceeds their slack (``z_i > s_i``: at an interior-
        point solution one of the two tends to zero for every row, whatever the scaling), kept while
        linearly independent. Each step solves the equality-constrained QP of the working set (KKT
        system) and moves towards its solution as far as the other rows allow (ratio test): a blocking
        row joins the set; at a full step the row with the most negative multiplier leaves it
        (Nocedal & Wright, algorithm 16.3). At most :attr:`_polish_steps` steps. The result is kept only
        if it is feasible with multipliers of the right sign (returned with True: a verified KKT point,
        hence the exact optimum of this strictly convex QP); otherwise clarabel's own answer is returned
        with False. (An earlier version only swapped rows without the ratio test and cycled on the tilt
        QP at N·T ≥ 2.4 s, where clarabel's own answer was up to 25 % above the optimal objective.)
        """
        S_rows, e, C_eq, d_eq = self._inequalities(A, lba, uba, lbx, ubx)
        n, n_eq = self.qp.n_x, C_eq.shape[0]
        active = _independent_rows(C_eq, S_rows, z[self._n_eq :], s[self._n_eq :])
        feas_tol = self.cfg.primal_tolerance * 10
        xc = x.copy()
        for _ in range(self._polish_steps):
            sol = self._working_set_kkt(q, C_eq, d_eq, S_rows[active], e[active])
            if sol is None:
                return x, False
            xt, lam = sol[:n], sol[n + n_eq :]
            step = xt - xc
            # ratio test on the rows outside the working set that the step moves towards their bound
            Sp = S_rows @ step if len(e) else np.zeros(0)
            room = e - S_rows @ xc if len(e) else np.zeros(0)
            moving = ~active & (Sp > 1e-14 * (1.0 + np.abs(room)))
            alpha, block = 1.0, -1
            if moving.any():
                ratios = np.maximum(room[moving], 0.0) / Sp[moving]
                k = int(np.argmin(ratios))
                if ratios[k] < 1.0:
                    alpha, block = float(ratios[k]), int(np.where(moving)[0][k])
            xc = xc + alpha * step
            if block >= 0:
                active[block] = True
                continue
            lam_tol = 1e-9 * max(1.0, float(np.abs(sol[n:]).max(initial=0.0)))
            if lam.size and lam.min() < -lam_tol:
                idx = np.where(active)[0]
                active[idx[int(np.argmin(lam))]] = False  # one row at a time: the most negative
                continue
            if max_violation(xt, A, lba, uba, lbx, ubx) <= feas_tol:
                return xt, True
            return x, False
        return x, False

    def _polish_swap(self, x, z, s, q, A, lba, uba, lbx, ubx) -> tuple[np.ndarray, bool]:
        """The polish of earlier versions, tried when :meth:`_polish` finds no verified point: exact
        solution on the active set identified by clarabel, corrected by swaps (kept only if it checks out).

        The initial active set is the rows whose dual exceeds their slack (``z_i > s_i``: at an interior-
        point solution one of the two tends to zero for every row, whatever the scaling). At most
        :attr:`_polish_steps` primal-dual active-set corrections follow (drop rows with a multiplier of
        the wrong sign, add the most violated row), since an interior point stopped at its tolerance may
        still hesitate on weakly active rows. The result is kept only if it is feasible with multipliers
        of the right sign (returned with True: a verified KKT point, hence the exact optimum of this
        strictly convex QP); otherwise clarabel's own answer is returned with False.
        """
        S_rows, e, C_eq, d_eq = self._inequalities(A, lba, uba, lbx, ubx)
        n, n_eq = self.qp.n_x, C_eq.shape[0]
        active = z[self._n_eq :] > s[self._n_eq :]
        feas_tol = self.cfg.primal_tolerance * 10
        for _ in range(self._polish_steps):
            sol = self._working_set_kkt(q, C_eq, d_eq, S_rows[active], e[active])
            if sol is None:
                return x, False
            xp, lam = sol[:n], sol[n + n_eq :]
            lam_tol = 1e-9 * max(1.0, float(np.abs(sol[n:]).max(initial=0.0)))
            if lam.size and lam.min() < -lam_tol:
                idx = np.where(active)[0]
                active[idx[lam < -lam_tol]] = False
                continue
            g = S_rows @ xp - e if len(e) else np.zeros(0)
            g[active] = 0.0
            if g.size and g.max() > feas_tol:
                active[int(np.argmax(g))] = True
                continue
            if max_violation(xp, A, lba, uba, lbx, ubx) <= feas_tol:
                return xp, True
            return x, False
        return x, False


def _independent_rows(C_eq: np.ndarray, S_rows: np.ndarray, z: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The initial active set of the polish: the inequality rows whose dual exceeds their slack
    (``z_i > s_i``), taken in decreasing ``z_i / s_i`` and kept only while they are linearly independent
    of the equality rows and of the rows kept before (an interior point stopped short of its tolerance
    may flag more rows than there are variables, which makes the KKT matrix singular)."""
    n = S_rows.shape[1]
    active = np.zeros(len(z), dtype=bool)
    candidates = np.where(z > s)[0]
    order = candidates[np.argsort(-(z[candidates] / np.maximum(s[candidates], 1e-300)))]
    basis = C_eq.copy()
    rank = np.linalg.matrix_rank(basis) if basis.shape[0] else 0
    for i in order:
        if rank >= n:
            break
        trial = np.vstack([basis, S_rows[i]])
        r = np.linalg.matrix_rank(trial)
        if r > rank:
            basis, rank = trial, r
            active[i] = True
    return active
