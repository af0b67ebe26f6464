"""Exact active-set answers of smooth separable stages: the polish of an interior-point point
to the exact optimum, the multiplier-space Newton method of single-stage criteria, its fast path
from a previous solve's multipliers, the tightening of a lexicographic cap and the final
refinement of the equilibrium (package overview in `spinekit.core.recruitment`). Units: N, N·m;
activations dimensionless."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, NamedTuple

import numpy as np
import scipy.sparse as sp

from spinekit.core.recruitment.problem import _by_values, _to_csc

if TYPE_CHECKING:
    from spinekit.core.recruitment.recruiter import _Compiled, _Warm


class SeparableTerms(NamedTuple):
    """What ``Criterion.polish_terms`` may return for a smooth separable stage Σ gᵢ(uᵢ).

    The first three fields are the original protocol (a plain ``(grad, hess, upper)`` tuple is
    still accepted): ``grad(u)`` (n,) the derivatives gᵢ'(uᵢ), ``hess(u)`` (n,) the second
    derivatives, ``upper`` (n,) or ``inf`` the bound the stage adds beyond ``upper_bound``.
    ``inverse(t)`` (optional) returns the u ≥ 0 with gᵢ'(uᵢ) = tᵢ (0 where tᵢ ≤ gᵢ'(0)), ignoring
    upper bounds; without it the Recruiter inverts ``grad`` numerically (safeguarded Newton).
    """

    grad: Callable
    hess: Callable
    upper: Any
    inverse: Callable | None = None


class _Separable:
    """A stage Σ gᵢ(uᵢ) with 0 ≤ u ≤ ub, seen from its multipliers: for tᵢ = aᵢᵀν the minimiser
    of gᵢ(uᵢ) − tᵢuᵢ over the bounds is u(t) (the inverse of g', clipped), and du/dt = 1/g''
    where the muscle is off its bounds (0 on them). The dual of the stage is concave with
    gradient d − A u(Aᵀν): the semismooth Newton method of ``Recruiter._kkt_newton``."""

    def __init__(self, terms, n: int, upper_bound: bool):
        self.grad, self.hess, upper = terms[0], terms[1], terms[2]
        self.inverse = terms[3] if len(terms) > 3 else None
        ub = np.broadcast_to(np.asarray(upper, float), (n,)).astype(float)
        self.ub = np.minimum(ub, 1.0) if upper_bound else ub
        self.g0 = np.broadcast_to(np.asarray(self.grad(np.zeros(n)), float), (n,))
        self.finite = np.isfinite(self.ub)
        self.g_ub = np.where(self.finite, np.asarray(self.grad(np.where(self.finite, self.ub, 0.0)), float),
                             np.inf)

    def primal(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u(t), du/dt)."""
        on = t > self.g0
        if self.inverse is not None:
            u = np.asarray(self.inverse(np.where(on, t, self.g0)), float)
        else:
            u = self._invert(t, on)
        u = np.where(on, np.minimum(np.maximum(u, 0.0), self.ub), 0.0)
        at_ub = self.finite & (t >= self.g_ub)
        u[at_ub] = self.ub[at_ub]
        free = on & ~at_ub & (u > 0.0)
        h = np.asarray(self.hess(np.where(free, u, 1.0)), float)
        with np.errstate(divide="ignore", invalid="ignore"):
            D = np.where(free & (h > 0), 1.0 / h, 0.0)
        if not np.all(np.isfinite(D)):
            D = np.where(np.isfinite(D), D, 0.0)
        return u, D

    def _invert(self, t: np.ndarray, on: np.ndarray) -> np.ndarray:
        """gᵢ'(u) = tᵢ by bracketing and safeguarded Newton (vectorised; g' increasing)."""
        n = t.size
        lo = np.zeros(n)
        hi = np.where(self.finite, self.ub, 1.0)
        for _ in range(200):  # widen until g'(hi) ≥ t
            short = on & ~self.finite & (np.asarray(self.grad(hi), float) < t)
            if not short.any():
                break
            hi = np.where(short, 2.0 * hi, hi)
        u = 0.5 * (lo + hi)
        tscale = np.maximum(np.abs(t), 1e-300)
        for _ in range(100):
            g = np.asarray(self.grad(u), float) - t
            done = (np.abs(g) <= 4e-16 * tscale) | (hi - lo <= 4e-16 * np.maximum(hi, 1e-300))
            if np.all(done | ~on):
                break
            lo = np.where(g < 0, u, lo)
            hi = np.where(g > 0, u, hi)
            h = np.asarray(self.hess(np.maximum(u, 1e-300)), float)
            with np.errstate(divide="ignore", invalid="ignore"):
                nu_ = u - g / h
            bad = ~np.isfinite(nu_) | (nu_ <= lo) | (nu_ >= hi)
            u = np.where(done, u, np.where(bad, 0.5 * (lo + hi), nu_))
        return u


class _NullFactor:
    """Left null space Q (m, q) of the reaction columns B (m, k) (orthonormal, Qᵀ B = 0) and
    least-squares reactions z = B⁺ r: Householder QR, or the SVD (minimum-norm z) when B is
    rank deficient."""

    def __init__(self, B):
        import scipy.linalg as sla

        m, k = B.shape
        self.m, self.k = m, k
        self.svd = None
        if k == 0:
            self.Q = np.eye(m)
            self.Q1 = np.zeros((m, 0))
            self.R = np.zeros((0, 0))
            return
        Bd = B.toarray() if sp.issparse(B) else np.asarray(B, float)
        if k < m:
            Qf, Rf = sla.qr(Bd, mode="full", check_finite=False)
            R = Rf[:k]
            rcond = 0.0
            if np.all(np.isfinite(R)) and np.all(np.diag(R) != 0):
                rcond = float(sla.lapack.dtrcon(R, norm="1", uplo="U", diag="N")[0])
            if rcond > 1e-11:
                self.Q, self.Q1, self.R = Qf[:, k:], Qf[:, :k], R
                return
        U, s, Vt = np.linalg.svd(Bd, full_matrices=True)
        rk = int(np.sum(s > 1e-10 * max(s[0], 1e-300))) if s.size else 0
        self.Q, self.svd = U[:, rk:], (U[:, :rk], s[:rk], Vt[:rk])

    def reactions(self, rhs: np.ndarray) -> np.ndarray:
        import scipy.linalg as sla

        if self.k == 0:
            return np.zeros(0)
        if self.svd is not None:
            U1, s, Vt = self.svd
            return Vt.T @ ((U1.T @ rhs) / s) if s.size else np.zeros(self.k)
        return sla.solve_triangular(self.R, self.Q1.T @ rhs, check_finite=False)


def _svd(B) -> tuple:
    """(U, s, Vt, rank) of a sparse (m, k) matrix, full U (m, m); rank at 1e-10 relative."""
    m = B.shape[0]
    if not B.shape[1]:
        return np.eye(m), np.zeros(0), np.zeros((0, 0)), 0
    Ub, sb, Vtb = np.linalg.svd(B.toarray(), full_matrices=True)
    rk = int(np.sum(sb > 1e-10 * max(sb[0], 1e-300))) if sb.size else 0
    return Ub, sb, Vtb, rk


def _projection(svd, AF, d_rest):
    """Left null space Q of B from its SVD, Qᵀ A_F, Qᵀ d and the SVD (for the least-squares λ)."""
    Ub, sb, Vtb, rk = svd
    Q = Ub[:, rk:]
    QA = (AF.T @ Q).T if AF.shape[1] else np.zeros((Q.shape[1], 0))
    return Q, QA, Q.T @ d_rest, (Ub, sb, Vtb, rk)


def _kkt_certificate(Q, A, CU, g, F, lo, hi, offU, dtol) -> bool:
    """Is there an equation multiplier ν = Q μ with aᵢᵀν = gᵢ on the free muscles, ≥ gᵢ on
    those at their upper bound, ≤ gᵢ at zero, and bⱼᵀν ≤ 0 for unilateral reactions at zero?
    (the KKT conditions when the multipliers are not unique). The free muscles' equations fix
    μ = μ₀ + N t up to the null space N; the sign conditions are then a small LP in t."""
    from scipy.optimize import linprog

    QA = (A.T @ Q).T  # (m', n)
    Fi = np.flatnonzero(F)
    if Fi.size:
        U, sv, Vt = np.linalg.svd(QA[:, Fi].T, full_matrices=True)  # (|F|, m')
        rk = int(np.sum(sv > 1e-10 * max(sv[0], 1e-300))) if sv.size else 0
        mu0 = Vt[:rk].T @ ((U[:, :rk].T @ g[Fi]) / sv[:rk]) if rk else np.zeros(Q.shape[1])
        if np.max(np.abs(QA[:, Fi].T @ mu0 - g[Fi]), initial=0.0) > 10 * dtol:
            return False
        N = Vt[rk:].T
    else:
        mu0 = np.zeros(Q.shape[1])
        N = np.eye(Q.shape[1])
    # rows G (μ₀ + N t) ≤ h: hi: −aᵀν ≤ −g; lo: aᵀν ≤ g; unilateral at zero: bᵀν ≤ 0
    G = [-QA[:, hi].T, QA[:, lo].T]
    h = [-g[hi], g[lo]]
    if CU.shape[1] and np.any(offU):
        QB = (CU.T @ Q)  # (kU, m')
        G.append(QB[offU])
        h.append(np.zeros(int(offU.sum())))
    G = np.vstack(G) if G else np.zeros((0, Q.shape[1]))
    h = np.concatenate(h) + 10 * dtol - G @ mu0
    if G.shape[0] == 0:
        return True
    if N.shape[1] == 0:
        return bool(np.all(h >= 0))
    GN = G @ N
    sol = linprog(np.zeros(N.shape[1]), A_ub=GN, b_ub=h, bounds=[(None, None)] * N.shape[1],
                  method="highs")
    return sol.status == 0


def _psd_solve(AQ: np.ndarray, D: np.ndarray, F: np.ndarray) -> np.ndarray | None:
    """δ with (Qᵀ A D Aᵀ Q + εI) δ = F (Cholesky; a tiny ridge ε keeps it definite when fewer
    muscles are free than there are equations left)."""
    import scipy.linalg as sla

    q = F.size
    if q == 0:
        return np.zeros(0)
    free = D > 0
    S = AQ[free] * np.sqrt(D[free])[:, None]             # (n_free, q), C order
    H = sla.blas.dsyrk(1.0, S.T, lower=0) if S.size else np.zeros((q, q))  # upper triangle of SᵀS
    tr = float(np.trace(H)) / q
    ridge = 1e-13 * tr if tr > 0 else 1e-300
    for _ in range(4):
        Hr = H.copy()
        Hr[np.diag_indices_from(Hr)] += ridge
        try:
            c = sla.cho_factor(Hr, lower=False, check_finite=False)
            return sla.cho_solve(c, F, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            ridge = max(ridge * 1e3, 1e-300)
    return None


def _column_norms(M) -> np.ndarray:
    M = sp.csc_array(M)
    return np.sqrt(np.asarray(M.multiply(M).sum(axis=0)).ravel())


def _sym_solve(S: np.ndarray, rhs: np.ndarray, full_rank: bool) -> np.ndarray | None:
    """S x = rhs for symmetric positive semidefinite S: Cholesky when S should be definite,
    otherwise (or if that fails) the minimum-norm solution from its eigen-decomposition."""
    import scipy.linalg as sla

    if not rhs.size:
        return np.zeros(0)
    if full_rank:
        tr = float(np.trace(S)) / S.shape[0]
        Sr = S + np.eye(S.shape[0]) * (1e-14 * tr if tr > 0 else 1e-300)
        try:
            c = sla.cho_factor(Sr, check_finite=False)
            diag = np.abs(np.diag(c[0]))
            if diag.min() > 1e-6 * diag.max():
                return sla.cho_solve(c, rhs, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            pass
    try:
        lam, V = np.linalg.eigh(S)
    except np.linalg.LinAlgError:
        return None
    keep = lam > 1e-12 * max(float(lam.max(initial=0.0)), 1e-300)
    return V[:, keep] @ ((V[:, keep].T @ rhs) / lam[keep])


def _primal_finish(AQ, qd, sep: _Separable, u, mu, extra_rows, r_target: float, max_iter: int = 30):
    """Newton's method on the muscles off their bounds, the others held there (the equality
    constrained problem Qᵀ A u = Qᵀ d), then multipliers μ that certify optimality: gᵢ'(uᵢ) =
    aᵢᵀQμ on the free muscles and the right sign on the others (and ``extra_rows``: G μ ≤ h).
    When μ is not unique (fewer free muscles than equations left) a small LP picks one with
    the right signs; muscles whose multiplier still has the wrong sign are released (a
    primal-dual active-set step, a few times). Returns ``(u, μ, iterations)`` or None."""
    from scipy.optimize import linprog

    ub = sep.ub
    u = np.clip(np.asarray(u, float).copy(), 0.0, ub)
    q = AQ.shape[1]
    lo = u <= 0.0
    hi = sep.finite & (u >= ub) & ~lo
    iters = 0
    g0, g_ub = sep.g0, sep.g_ub
    for _release in range(6):
        # Newton steps on the free set (muscles meeting a bound join it there)
        r_prev, stuck, steps = np.inf, 0, 0
        # a bound hit only moves a muscle to the fixed set (at most n of them), so it does not
        # count against the budget of full Newton steps
        for _it in range(max_iter + AQ.shape[0]):
            Fm = ~(lo | hi)
            AF = AQ[Fm]
            uF = u[Fm]
            g = np.asarray(sep.grad(u), float)[Fm]
            h = np.asarray(sep.hess(np.where(Fm, u, 1.0)), float)[Fm]
            if not np.all(np.isfinite(h)) or np.any(h <= 0):
                return None
            Dm = 1.0 / h
            rest = qd - (AQ[hi].T @ ub[hi] if hi.any() else 0.0)
            r = rest - AF.T @ uF
            gmax = max(float(np.max(np.abs(g), initial=0.0)), 1e-300)
            if float(np.max(np.abs(r), initial=0.0)) <= r_target and \
                    float(np.max(np.abs(AF @ mu - g), initial=0.0)) <= 1e-10 * gmax:
                break  # balanced and stationary (e.g. straight from the multiplier iteration)
            if steps >= max_iter:
                return None
            S = (AF.T * Dm) @ AF
            mu_new = _sym_solve(S, r + AF.T @ (Dm * g), full_rank=int(Fm.sum()) >= q)
            if mu_new is None or not np.all(np.isfinite(mu_new)):
                return None
            step = Dm * (AF @ mu_new - g)
            iters += 1
            alpha = 1.0
            dn = step < 0
            if dn.any():
                alpha = min(alpha, float(np.min(-uF[dn] / step[dn])))
            up = (step > 0) & np.isfinite(ub[Fm])
            if up.any():
                alpha = min(alpha, float(np.min((ub[Fm][up] - uF[up]) / step[up])))
            mu = mu_new
            if alpha < 1.0:  # a bound is reached: it joins the fixed set
                idx = np.flatnonzero(Fm)
                newu = np.clip(uF + alpha * step, 0.0, ub[Fm])
                u[idx] = newu
                hit_lo = (dn & (newu <= uF * 1e-12 + 1e-300)) | (newu <= 0.0)
                hit_hi = up & (newu >= ub[Fm] * (1 - 1e-14))
                if not (hit_lo.any() or hit_hi.any()):
                    j = int(np.argmin(np.where(dn, -uF / np.where(dn, step, -1.0), np.inf)))
                    hit_lo[j] = True
                u[idx[hit_lo]] = 0.0
                lo[idx[hit_lo]] = True
                u[idx[hit_hi]] = ub[idx[hit_hi]]
                hi[idx[hit_hi]] = True
                continue
            u[Fm] = uF + step
            steps += 1
            rn = float(np.max(np.abs(r), initial=0.0))
            umax = max(float(np.max(u, initial=0.0)), 1e-300)
            if float(np.max(np.abs(step), initial=0.0)) <= 1e-10 * umax and rn <= r_target:
                break  # the last full step was tiny: equilibrium and stationarity to round-off
            stuck = stuck + 1 if (rn > 0.5 * r_prev and rn > r_target) else 0
            r_prev = rn
            if stuck >= 3:
                return None  # this free set cannot balance the equations
        else:
            return None
        # multipliers with the right signs
        Fm = ~(lo | hi)
        g = np.asarray(sep.grad(u), float)
        gscale = max(float(np.max(np.abs(g), initial=0.0)), 1e-300)
        dtol = 1e-9 * gscale
        t = AQ @ mu
        if float(np.max(np.abs(t[Fm] - g[Fm]), initial=0.0)) > 1e3 * dtol:
            return None  # not stationary: should not happen after the Newton steps
        G = [AQ[lo], -AQ[hi]]
        hv = [g0[lo], -g_ub[hi]]
        if extra_rows is not None:
            G.append(extra_rows[0])
            hv.append(extra_rows[1])
        G = np.vstack(G) if G else np.zeros((0, q))
        hv = np.concatenate(hv) if hv else np.zeros(0)
        viol = G @ mu - hv
        if not viol.size or float(np.max(viol)) <= dtol:
            return u, mu, iters
        AF = AQ[Fm]
        if AF.shape[0]:
            _, sv, Vt = np.linalg.svd(AF, full_matrices=True)
            rk = int(np.sum(sv > 1e-10 * max(float(sv.max(initial=0.0)), 1e-300)))
            Nsp = Vt[rk:].T
        else:
            Nsp = np.eye(q)
        if Nsp.shape[1]:  # multipliers not unique: look for ones with the right signs
            sol = linprog(np.zeros(Nsp.shape[1]), A_ub=G @ Nsp, b_ub=hv - G @ mu - 0.5 * dtol,
                          bounds=[(None, None)] * Nsp.shape[1], method="highs")
            if sol.status == 0:
                mu2 = mu + Nsp @ sol.x
                if float(np.max(G @ mu2 - hv, initial=0.0)) <= dtol:
                    return u, mu2, iters
        # release the muscles at a bound whose multiplier has the wrong sign (active set step)
        nlo, nhi = int(lo.sum()), int(hi.sum())
        bad = viol[:nlo + nhi] > dtol
        if not bad.any():
            return None  # only the extra rows are violated: not for this routine to fix
        idx_lo = np.flatnonzero(lo)[bad[:nlo]]
        idx_hi = np.flatnonzero(hi)[bad[nlo:nlo + nhi]]
        if idx_lo.size:
            start, _ = sep.primal(t)
            lo[idx_lo] = False
            u[idx_lo] = np.maximum(start[idx_lo], 1e-8 * max(float(np.max(u, initial=0.0)), 1e-12))
        hi[idx_hi] = False
    return None


def _fit_multipliers(AQ: np.ndarray, sep: _Separable, u0: np.ndarray | None) -> np.ndarray:
    """μ with (Qᵀ A)ᵢᵀ μ ≈ gᵢ'(uᵢ) over the clearly free muscles (least squares)."""
    q = AQ.shape[1]
    if u0 is None or q == 0:
        return np.zeros(q)
    u0 = np.asarray(u0, float)
    umax = float(np.max(u0, initial=0.0))
    S = (u0 > 1e-3 * umax) & (u0 < sep.ub * (1.0 - 1e-6)) if umax > 0 else np.zeros(u0.shape, bool)
    if not S.any():
        return np.zeros(q)
    g = np.asarray(sep.grad(u0), float)
    AS = AQ[S]
    # normal equations (a start for Newton's method: accuracy matters little, and LAPACK's
    # least squares is slow under BLAS thread contention)
    import scipy.linalg as sla

    H = sla.blas.dsyrk(1.0, np.ascontiguousarray(AS).T, lower=0)   # AᵀA, upper triangle
    H = np.triu(H) + np.triu(H, 1).T
    mu = _sym_solve(H, AS.T @ g[S], full_rank=AS.shape[0] >= q)
    return np.zeros(q) if mu is None or not np.all(np.isfinite(mu)) else mu



class ActiveSet:
    """The exact active-set methods of `Recruiter` (a mixin: they use its bounds, matrices,
    tolerances and error helpers): `_polish` / `_polish_exact` after an interior-point solve,
    `_kkt_newton` (multiplier-space Newton), `_warm_solve` (the fast path), `_tighten` (a
    lexicographic cap made exact) and `_finish` (clip and refine the equilibrium)."""

    def _finish(self, problem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip to bounds, then (if ``refine``) remove the equilibrium residual by small
        minimum-norm corrections. Each variable is weighted by its room to the nearest bound
        (capped at 1, at least 1e-3 for muscles, 1e-3 for reserves), so variables close to a
        bound hardly move; a variable whose step would cross its bound is held where it is
        and the step recomputed without it. Variables on or next to a bound therefore still
        take part, moving away from it — an equation carried only by nearly idle muscles (an
        interior-point answer leaves many at 1e-8…1e-6) is balanced too."""
        lb, ub = self._bounds(problem)
        x = np.clip(x, lb, ub)
        res = problem.d - self._apply(problem, x)
        if not self.refine or not problem.m:
            return res, x
        target = 1e-3 * self._tol(problem, problem.d)
        if np.max(np.abs(res)) <= target:
            return res, x  # already balanced far below the tolerance (e.g. after polishing)
        M = self._full_matrix(problem)
        n, kU, nr = problem.n, int(problem.unilateral.sum()), problem.n_reserves
        held = np.zeros(x.size, dtype=bool)
        for _ in range(12):
            if np.max(np.abs(res)) <= target:
                break
            margin_lo = np.where(np.isfinite(lb), x - lb, np.inf)
            margin_hi = np.where(np.isfinite(ub), ub - x, np.inf)
            room = np.clip(np.minimum(margin_lo, margin_hi), 1e-3, 1.0)
            room[n:] = 1.0  # reactions (free, or unilateral away from zero)
            room[n + kU:n + kU + nr] = 1e-3  # reserves: penalised, moved last
            cols = np.flatnonzero(~held)
            if cols.size == 0:
                break
            r_ = room[cols]
            Mf = M[:, cols] @ sp.diags_array(r_)
            if problem.m * cols.size <= 4_000_000:
                step_c = r_ * np.linalg.lstsq(Mf.toarray(), res, rcond=1e-14)[0]
            else:  # pragma: no cover - very large problems
                from scipy.sparse.linalg import lsqr

                step_c = r_ * lsqr(Mf, res, atol=1e-14, btol=1e-14, iter_lim=10 * cols.size)[0]
            step = np.zeros(x.size)
            step[cols] = step_c
            cross = (step < -margin_lo) | (step > margin_hi)
            if cross.any():
                held |= cross  # hold them (at their value) and recompute the step
                continue
            xn = np.clip(x + step, lb, ub)
            rn = problem.d - M @ xn
            if np.max(np.abs(rn)) >= np.max(np.abs(res)):
                break
            x, res = xn, rn
            held[:] = False
        return res, x

    def _tighten(self, problem, c: _Compiled, x, values, w, hi, tol) -> tuple[np.ndarray, bool]:
        """Exact first-stage optimum for a two-stage criterion whose second-stage bounds are
        affine in the cap (min/max: uᵢ ≤ cap/wᵢ). With the muscles at the cap moving together
        as ``upper(c)``, the equations determine c; the second stage is then re-polished at
        that exact cap, so the muscles at the maximum share exactly the same activity.
        ``tol``: the (relative, absolute) cap slack the stage was solved with. Returns the
        point and whether it was tightened (else ``x`` unchanged)."""
        crit = self.criterion
        n, kU, nr = problem.n, int(problem.unilateral.sum()), problem.n_reserves
        try:
            up0 = np.broadcast_to(np.asarray(crit.polish_terms(1, w, [0.0])[2], float), (n,))
            up1 = np.broadcast_to(np.asarray(crit.polish_terms(1, w, [1.0])[2], float), (n,))
        except Exception:  # noqa: BLE001 - hook not affine in the cap
            return x, False
        slope = up1 - up0
        if not np.all(np.isfinite(slope)) or np.all(slope <= 0):
            return x, False
        u = x[:n]
        a = x[n + kU:n + kU + nr]
        lamU = x[n:n + kU]
        rel, abs_ = tol
        res_cost = 0.0
        if nr:
            import cvxpy as cp

            res_cost = self.reserve_penalty * float(crit.reserve_cost(cp.Constant(a)).value)
        cap_used = values[0] + rel * abs(values[0]) + abs_ - res_cost
        at_cap = up0 + cap_used * slope
        A = problem.muscle_matrix
        Cr = _to_csc(problem.C_reaction)
        CU = Cr[:, np.flatnonzero(problem.unilateral)]
        CF = Cr[:, np.flatnonzero(~problem.unilateral)]
        onU = np.flatnonzero(lamU > 1e-9 * max(1.0, float(np.abs(lamU).max()) if kU else 1.0))
        # the cap's slack may have let some muscles drop below it (amplified, ~1e-5): try the
        # muscles within a growing distance of the cap as the set that sits exactly at it
        for thr in (1e-6, 1e-5, 1e-4, 1e-3, 1e-2):
            H = (slope > 0) & (u >= at_cap - thr * np.abs(at_cap))
            if not H.any():
                return x, False
            Z = (u <= 1e-6 * max(1e-12, float(u.max()))) & ~H  # (unpolished zeros ≈ 1e-8)
            ub_fixed = hi & ~H
            F = ~(H | Z | ub_fixed)
            rhs = problem.d - (problem.reserve_matrix @ a if nr else 0.0) - A[:, np.flatnonzero(H)] @ up0[H]
            if ub_fixed.any():
                rhs = rhs - A[:, np.flatnonzero(ub_fixed)] @ u[ub_fixed]
            col = A[:, np.flatnonzero(H)] @ slope[H]
            # left null space of [A_F, B]: that of the reactions B (cached SVD), then of the
            # projected free-muscle columns inside it (a small SVD)
            Ub, _, _, rkB = self._svd_of(sp.hstack([CF, CU[:, onU]], format="csc"))
            Q1 = Ub[:, rkB:]
            P = (A[:, np.flatnonzero(F)].T @ Q1).T
            if P.shape[1] and P.shape[0]:
                U2, s2, _ = np.linalg.svd(P, full_matrices=True)
                r2 = int(np.sum(s2 > 1e-10 * max(s2[0], 1e-300))) if s2.size else 0
                Q = Q1 @ U2[:, r2:]
            else:
                Q = Q1
            qc, qr = Q.T @ col, Q.T @ rhs
            if np.linalg.norm(qc) <= 1e-9 * max(np.linalg.norm(col), 1e-300):
                continue  # the cap is not pinned down by this set: widen it
            cap_exact = float(qc @ qr / (qc @ qc))
            if np.linalg.norm(qc * cap_exact - qr) > 1e-8 * max(1.0, np.linalg.norm(qr)):
                return x, False  # inconsistent: the active set guess is wrong
            if not (cap_used * (1 - 1e-3) - 1e-12 <= cap_exact <= cap_used * (1 + 1e-6) + 1e-12):
                return x, False
            xn, ok = self._polish(problem, c, x, values, w, caps=[cap_exact * (1 + 1e-14) + 1e-300],
                                  trust_active=True)
            return (xn, True) if ok is not None else (x, False)
        return x, False

    def _polish(self, problem, c: _Compiled, x: np.ndarray, values: list[float], w,
                caps: list[float] | None = None, trust_active: bool = False):
        """Active-set Newton polish of the last stage (see ``Criterion.polish_terms``).

        Muscles near a bound are fixed there; the rest, the free reactions and the unilateral
        reactions off zero move along Newton steps of the equality-constrained problem (free
        reactions projected out); bounds met on the way join the fixed set, fixed variables
        whose multiplier has the wrong sign are released. The result replaces ``x`` only if it
        satisfies every bound, balances the equations at least as well and its objective is no
        worse."""
        import cvxpy as cp

        crit = self.criterion
        stage = len(values) - 1
        n, kU, nr = problem.n, int(problem.unilateral.sum()), problem.n_reserves
        a = x[n + kU:n + kU + nr]
        if caps is None and stage:
            res_cost = (self.reserve_penalty * float(crit.reserve_cost(cp.Constant(a)).value)) if nr else 0.0
            caps = [float(cp_.value) - res_cost for cp_ in c.caps[:stage]]  # as solved
        terms = self._polish_terms(stage, np.asarray(w, float), caps or [])
        if terms is None:
            return x, None
        grad, hess, upper = terms[0], terms[1], terms[2]
        ub = np.minimum(1.0 if getattr(crit, "upper_bound", False) else np.inf,
                        np.broadcast_to(np.asarray(upper, float), (n,)))
        A = problem.muscle_matrix
        Cr = _to_csc(problem.C_reaction)
        CU = Cr[:, np.flatnonzero(problem.unilateral)]
        CF = Cr[:, np.flatnonzero(~problem.unilateral)]
        d_fixed = problem.d - (problem.reserve_matrix @ a if nr else 0.0)
        u = np.clip(x[:n].copy(), 0.0, ub)
        lamU = np.maximum(x[n:n + kU].copy(), 0.0)
        umax = max(float(u.max()), 1e-12)
        lo = u <= max(1e-10, 1e-6 * umax)
        fin = np.isfinite(ub)
        hi = (~lo) & fin & (u >= np.where(fin, ub - 1e-6 * np.where(fin, np.maximum(ub, 1e-12), 0.0), np.inf))
        offU = lamU <= 1e-6 * max(1.0, float(lamU.max()) if kU else 1.0)
        ok = False
        for _outer in range(12):
            u[lo] = 0.0
            u[hi] = ub[hi]
            lamU[offU] = 0.0
            F = np.flatnonzero(~(lo | hi))
            onU = np.flatnonzero(~offU)
            Bs = sp.csc_array(sp.hstack([CF, CU[:, onU]], format="csc"))
            AF = sp.csc_array(A[:, F])
            d_rest = d_fixed - (A[:, np.flatnonzero(hi)] @ u[hi] if hi.any() else 0.0)
            # free reactions projected out: Q spans the left null space of B (SVD, cached while
            # B's values repeat); a sparse LU of the full KKT matrix was tried instead and was
            # slower at spine sizes
            proj = _projection(self._svd_of(Bs), AF, d_rest)
            hit = False
            nu = np.zeros(problem.m)
            prev = np.inf
            shrink = np.zeros(n, dtype=int)
            for _inner in range(40):
                uF = u[F]
                g = grad(u)[F]
                h = hess(u)[F]
                if F.size and (not np.all(np.isfinite(h)) or np.any(h <= 0)):
                    return x, None
                Q, QA, rhs0 = proj[:3]
                r = rhs0 - QA @ uF
                if QA.shape[0]:
                    S = (QA / h) @ QA.T
                    # least squares: S is singular when fewer muscles are free than equations
                    # (a vertex); then μ is the minimum-norm multiplier
                    mu = np.linalg.lstsq(S, r + QA @ (g / h), rcond=1e-13)[0]
                    step = (QA.T @ mu - g) / h
                else:
                    mu = np.zeros(0)
                    step = -g / h
                nu = Q @ mu
                alpha = 1.0
                lim_lo = step < 0
                if np.any(lim_lo):
                    alpha = min(alpha, float(np.min(-uF[lim_lo] / step[lim_lo])))
                lim_hi = (step > 0) & np.isfinite(ub[F])
                if np.any(lim_hi):
                    alpha = min(alpha, float(np.min((ub[F][lim_hi] - uF[lim_hi]) / step[lim_hi])))
                if alpha < 1.0:  # a bound is reached: it joins the fixed set
                    u[F] = np.clip(uF + alpha * step, 0.0, ub[F])
                    newlo = F[(u[F] <= 1e-14 * umax) & lim_lo]
                    newhi = F[(u[F] >= ub[F] * (1 - 1e-14)) & lim_hi]
                    if newlo.size == 0 and newhi.size == 0:
                        j = F[int(np.argmin(np.where(lim_lo, uF, np.inf)))] if np.any(lim_lo) else F[0]
                        newlo = np.array([j])
                    lo[newlo] = True
                    hi[newhi] = True
                    hit = True
                    break
                u[F] = uF + step
                # a muscle whose optimum is 0 with zero slope there (uᵖ with no first-order
                # pull) is only approached linearly by Newton: losing ≥ 5 % per step, 4 steps
                # in a row, marks it as going to its lower bound
                going = step <= -0.05 * uF
                shrink[F] = np.where(going, shrink[F] + 1, 0)
                if np.any(shrink[F] >= 4):
                    lo[F[shrink[F] >= 4]] = True
                    hit = True
                    break
                size = float(np.max(np.abs(step), initial=0.0))
                if size <= 1e-12 * umax or (_inner >= 2 and size >= 0.5 * prev and not going.any()):
                    break  # converged, or at round-off
                prev = size
            if hit:
                continue
            # check the fixed variables' reduced costs with the equations' multipliers ν
            def underdetermined() -> bool:  # ν not unique (fewer free muscles than equations)
                return bool(proj[1].shape[0]) and np.linalg.matrix_rank(proj[1]) < proj[1].shape[0]

            if trust_active and underdetermined():
                ok = True  # keep the given active set
                break
            gfull = grad(u)
            rc = gfull - A.T @ nu
            dtol = 1e-9 * max(1e-300, float(np.max(np.abs(gfull)))) + 1e-14
            bad_lo = np.flatnonzero(lo & (rc < -dtol))
            bad_hi = np.flatnonzero(hi & (rc > dtol))
            bad_U = np.flatnonzero(offU & ((CU.T @ nu) > dtol)) if kU else np.zeros(0, int)
            if bad_lo.size == 0 and bad_hi.size == 0 and bad_U.size == 0:
                ok = True
                break
            if underdetermined() and _kkt_certificate(proj[0], A, CU, gfull, F, lo, hi, offU, dtol):
                ok = True  # multipliers not unique, but some choice satisfies every sign
                break
            if _outer >= 3 and bad_lo.size + bad_hi.size + bad_U.size > max(10, n // 10):
                break  # the active set is far off (e.g. many tiny activations under p = 3,
                #        where Newton in u is ill-conditioned): keep the solver's answer
            lo[bad_lo] = False
            hi[bad_hi] = False
            offU[bad_U] = False
        if not ok:
            return x, None
        Ub, sb, Vtb, rk = proj[3]  # reactions from the balanced remainder (least squares)
        rest = d_fixed - A @ u
        lam_b = Vtb[:rk].T @ ((Ub[:, :rk].T @ rest) / sb[:rk]) if rk else np.zeros(Bs.shape[1])
        lamF = lam_b[:CF.shape[1]]
        lamU_new = lamU.copy()
        lamU_new[onU] = lam_b[CF.shape[1]:]
        if kU and np.any(lamU_new < -1e-9 * max(1.0, float(np.abs(lamU_new).max()))):
            return x, None
        lamU_new = np.maximum(lamU_new, 0.0)
        xn = np.concatenate([u, lamU_new, a, lamF])
        M = self._full_matrix(problem)
        if np.max(np.abs(problem.d - M @ xn), initial=0.0) > \
                max(np.max(np.abs(problem.d - M @ x), initial=0.0), self._tol(problem, problem.d)):
            return x, None
        # the bounds, the equilibrium and the KKT sign conditions were all checked above: the
        # polished point is the exact optimum for this active set (no objective comparison with
        # the solver's point, which may violate bounds by its feasibility tolerance)
        return xn, hi

    # -- exact active-set solution of smooth separable stages ------------------------------
    def _null_factor(self, B) -> _NullFactor:
        """``_NullFactor`` of the reaction block B, re-used while its values repeat (static
        reaction columns, the outer iterations of one frame)."""
        return _by_values(self._null_cache, B, _NullFactor)

    def _separable(self, problem, w, stage: int = 0, caps=()) -> _Separable | None:
        terms = self._polish_terms(stage, np.asarray(w, float), list(caps))
        if terms is None:
            return None
        return _Separable(terms, problem.n, bool(getattr(self.criterion, "upper_bound", False)))

    def _kkt_newton(self, problem, sep: _Separable, a: np.ndarray, onU: np.ndarray,
                    nu0: np.ndarray | None = None, u0: np.ndarray | None = None,
                    max_iter: int = 40, check_reserves: bool = False):
        """Exact solution of a smooth separable stage by a semismooth Newton method on its
        dual, started from multipliers ν₀ (m,) of the equations or fitted to activations u₀.

        Free reactions (and unilateral ones in contact, ``onU``) are projected out with the
        left null space Q of their columns, so ν = Q μ; for μ the activations are the exact
        minimisers u(Aᵀν) of the Lagrangian (``_Separable``), which makes stationarity, the
        bounds and the signs of the bound multipliers hold by construction, and Newton steps
        on Qᵀ(d − A u) = 0 (Jacobian Qᵀ A D Aᵀ Q, an exact line search on the concave dual)
        drive the equilibrium residual to round-off; a last linearised step removes what the
        square-root sensitivity of nearly idle muscles leaves. Reserves stay at ``a``.
        Verified before returning: equilibrium residual ≤ 1e-3 of the tolerance, stationarity
        of the free muscles, reduced costs of the muscles at their bounds, λ ≥ 0 for unilateral
        reactions in contact and bᵀν ≤ 0 for those off, |Rᵀν| ≤ reserve_penalty for idle
        reserves (``check_reserves``). Returns ``(x, ν, onU, iterations)`` or None."""
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return self._kkt_newton_run(problem, sep, a, onU, nu0, u0, max_iter, check_reserves)

    def _kkt_newton_run(self, problem, sep, a, onU, nu0, u0, max_iter, check_reserves):
        kU, nr = int(problem.unilateral.sum()), problem.n_reserves
        A = problem.muscle_matrix
        Cr = _to_csc(problem.C_reaction)
        CU = Cr[:, np.flatnonzero(problem.unilateral)]
        CF = Cr[:, np.flatnonzero(~problem.unilateral)]
        kF = CF.shape[1]
        d_fixed = problem.d - (problem.reserve_matrix @ a if nr and np.any(a) else 0.0)
        onU = np.asarray(onU, bool).copy()
        iters = 0
        for _outer in range(4):
            on_idx = np.flatnonzero(onU)
            B = sp.csc_array(sp.hstack([CF, CU[:, on_idx]], format="csc")) if on_idx.size else CF
            fac = self._null_factor(B)
            Q = fac.Q
            AQ = np.asarray(A.T @ Q)                    # (n, q): Qᵀ A transposed
            qd = Q.T @ d_fixed

            def evaluate(mu_):
                t_ = AQ @ mu_
                u_, D_ = sep.primal(t_)
                return t_, u_, D_, qd - u_ @ AQ

            starts = [Q.T @ v for v in (nu0 if isinstance(nu0, (list, tuple)) else [nu0])
                      if v is not None] or [_fit_multipliers(AQ, sep, u0)]
            best = None
            for mu_ in starts:  # the start with the smallest equilibrium residual
                ev = evaluate(mu_)
                fn_ = float(np.linalg.norm(ev[3]))
                if best is None or fn_ < best[0]:
                    best = (fn_, mu_, ev)
            _, mu, (t, u, D, F) = best
            fscale = max(float(np.max(np.abs(d_fixed), initial=0.0)),
                         float(np.max(np.abs(A @ u), initial=0.0)))
            tol = self.atol + self.rtol * max(1.0, fscale)
            fn = float(np.linalg.norm(F))
            stall = 0
            # phase 1: semismooth Newton on the dual (finds the active set)
            for _it in range(max_iter):
                if fn <= 1e-4 * tol or not np.isfinite(fn):
                    break
                delta = _psd_solve(AQ, D, F)
                slope0 = float(delta @ F) if delta is not None else np.nan
                if not np.isfinite(slope0) or slope0 <= 0.0:
                    break
                # exact line search on the concave dual: φ'(α) = δᵀ F(μ + α δ) → 0
                alpha, cand = 1.0, evaluate(mu + delta)
                s1 = float(delta @ cand[3])
                if s1 < -0.1 * slope0:
                    lo, slo, hi_, shi, side = 0.0, slope0, 1.0, s1, 0
                    for _ls in range(10):
                        alpha = lo + (hi_ - lo) * slo / (slo - shi)
                        alpha = min(max(alpha, lo + 1e-3 * (hi_ - lo)), hi_ - 1e-3 * (hi_ - lo))
                        cand = evaluate(mu + alpha * delta)
                        sa = float(delta @ cand[3])
                        if abs(sa) <= 0.1 * slope0:
                            break
                        if sa > 0:
                            lo, slo = alpha, sa
                            if side > 0:
                                shi *= 0.5  # Illinois: keep the bracket shrinking on both ends
                            side = 1
                        else:
                            hi_, shi = alpha, sa
                            if side < 0:
                                slo *= 0.5
                            side = -1
                same_set = np.array_equal(cand[2] > 0, D > 0)
                mu = mu + alpha * delta
                t, u, D, F = cand
                iters += 1
                fnew = float(np.linalg.norm(F))
                stall = stall + 1 if (fnew > 0.5 * fn and same_set) else 0
                fn = fnew
                if stall >= 2 and fn <= 1e-2 * tol:
                    break  # at the round-off floor
                if stall >= 4:
                    break  # the active set is settled but the multipliers are not unique
            if not np.isfinite(fn):
                return None
            # phase 2: Newton on the free muscles (equilibrium to round-off), then multipliers
            # with the right signs (a small LP when they are not unique)
            fin = _primal_finish(AQ, qd, sep, u, mu, self._certificate_rows(problem, Q, onU, CU,
                                                                             check_reserves),
                                 1e-4 * tol, max_iter=max(1, min(30, max_iter)))
            if fin is None:
                return None
            u, mu, pd_iters = fin
            iters += pd_iters
            nu = Q @ mu
            rest = d_fixed - A @ u
            zB = fac.reactions(rest)
            res = rest - B @ zB
            scale = max(fscale, float(np.max(np.abs(A @ u), initial=0.0)))
            tol = self.atol + self.rtol * max(1.0, scale)
            if not np.all(np.isfinite(res)) or float(np.max(np.abs(res), initial=0.0)) > 1e-3 * tol:
                return None
            lamU = np.zeros(kU)
            lamU[on_idx] = zB[kF:]
            if kU:  # contact: λ ≥ 0 where in contact, no pull (bᵀν ≤ 0) where not
                lam_scale = max(1.0, float(np.max(np.abs(zB), initial=0.0)))
                neg = onU & (lamU < -1e-9 * lam_scale)
                bnu = CU.T @ nu
                cn = _column_norms(CU) * max(np.linalg.norm(nu), 1e-300)
                pull = ~onU & (bnu > 1e-9 * cn)
                if neg.any() or pull.any():
                    onU = (onU & ~neg) | pull
                    nu0, u0 = nu, u
                    continue
                lamU = np.maximum(lamU, 0.0)
            if check_reserves and nr:
                if np.any(np.abs(problem.reserve_matrix.T @ nu) > self.reserve_penalty * (1.0 - 1e-9)):
                    return None
            x = np.concatenate([u, lamU, a, zB[:kF]])
            return x, nu, onU, iters
        return None

    def _certificate_rows(self, problem, Q, onU, CU, check_reserves):
        """Extra sign conditions on μ (rows G, bounds h with G μ ≤ h) for the multiplier
        certificate: no pull on unilateral reactions out of contact, idle reserves."""
        G, h = [], []
        off = np.flatnonzero(~onU)
        if off.size:
            Gc = np.asarray((CU[:, off].T @ Q))
            G.append(Gc)
            h.append(np.zeros(off.size))
        if check_reserves and problem.n_reserves:
            Gr = np.asarray(problem.reserve_matrix.T @ Q)
            P = self.reserve_penalty * (1.0 - 1e-9)
            G += [Gr, -Gr]
            h += [np.full(Gr.shape[0], P), np.full(Gr.shape[0], P)]
        if not G:
            return None
        return np.vstack(G), np.concatenate(h)

    def _polish_exact(self, problem, x: np.ndarray, w):
        """Exact optimum of a single-stage smooth separable criterion from a solver's point
        (multipliers fitted to its activations, reserves kept at its values). Returns
        ``(x, ν, onU)`` or None."""
        sep = self._separable(problem, w)
        if sep is None:
            return None
        n, kU, nr = problem.n, int(problem.unilateral.sum()), problem.n_reserves
        lamU = x[n:n + kU]
        onU = lamU > 1e-6 * max(1.0, float(np.max(np.abs(lamU), initial=0.0)))
        u0 = np.clip(x[:n], 0.0, sep.ub)
        a = x[n + kU:n + kU + nr].copy()
        try:
            out = self._kkt_newton(problem, sep, a, onU, u0=u0, max_iter=40)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            return None
        return None if out is None else out[:3]

    def _warm_solve(self, problem, ws: _Warm, w):
        """The fast path: the exact optimum from the previous solve's multipliers (and contact
        set), verified by its KKT conditions; None when it does not verify (→ interior point)."""
        sep = self._separable(problem, w)
        if sep is None:
            return None
        kU, nr = int(problem.unilateral.sum()), problem.n_reserves
        if nr and not ws.reserves_idle:
            return None  # reserves carried load last time: the interior point decides
        nu0 = ws.nu if ws.nu is not None and ws.nu.shape == (problem.m,) else None
        starts = [nu0]
        if nu0 is not None and ws.nu_prev is not None and ws.nu_prev.shape == nu0.shape:
            # also the linear extrapolation (a motion); if the Newton run from the better of the
            # two fails, the previous multipliers alone
            starts = [[nu0, 2.0 * nu0 - ws.nu_prev], nu0]
        onU = ws.onU if ws.onU.shape == (kU,) else np.zeros(kU, bool)
        for start in starts:
            try:
                out = self._kkt_newton(problem, sep, np.zeros(nr), onU, nu0=start, u0=ws.u,
                                       max_iter=self.fast_path_iterations, check_reserves=True)
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                out = None
            if out is not None:
                return out
        return None
