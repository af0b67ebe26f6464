"""Kinematic analysis in Cartesian body coordinates (docs/mechanics.md §1–4).

Coordinates: every moving body i has a pose (r_i, R_i); an increment is the 6-vector
[δr_i, δθ_i] (m, rad) in world axes with δR_i = [δθ_i]× R_i. The N = 6·n increments of the n
moving bodies (``model.bodies`` order) form the vector δq. Body velocities and accelerations
use the same layout: [v, ω] (m/s, rad/s) and [a, ω̇] (m/s², rad/s²) of the body frame origins.

Equations Φ(q, t) = 0, one per joint measure that is

- ``constrained`` (by the joint type):              Φ = m
- ``driven`` (a `Driver`, couplings included):       Φ = m − driver(t, variables)
- ``fdk`` (held by a supplementary driver):          Φ = m − fdk_value

Measures with role ``free`` give no equation. Φ_q (E × N) is assembled from the analytic joint
Jacobians (`spinekit.core.spatial.measures_and_jacobian`, vectorised here over joints).

Position analysis is Newton–Raphson with pose updates r += δr, R ← exp(δθ)·R. The step is the
least-squares solution of Φ_q δq = −Φ computed on a set of independent rows that a
rank-revealing analysis (SVD for the rank, Gram–Schmidt in preference order for the rows)
picks once per model, with an LU factorisation; redundant rows (e.g. the out-of-plane
constraints of a planar loop) are checked at convergence. If that fails the solver falls back
to dense rank-revealing least squares (LAPACK gelsy, QR with column pivoting) on all rows.

Velocities solve Φ_q v = −Φ_t; accelerations Φ_q a = γ with γ = −(dΦ_q/dt)·v − Φ_tt, where
(dΦ_q/dt)·v is the central difference [Φ_q(q ⊕ hv) − Φ_q(q ⊖ hv)]·v / 2h on the manifold (see
docs/mechanics.md for the method and its error).

Typical use::

    from spinekit.core.kinematics import solve_frame, solve_series, mobility
    state = solve_frame(model, t=0.5, variables={"flexion": (0.3, 0.0, 0.0)})
    state.measure("L4L5", "rz"), state.velocity, state.acceleration
    result = solve_series(model, times=np.linspace(0, 1, 21))
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from spinekit.core.drivers import evaluate, resolve_variables
from spinekit.core.cache import per_model
from spinekit.core.errors import Diagnostic, SpinekitError
from spinekit.core.model import GROUND, JOINT_CONSTRAINS, MEASURES, Joint, MeasureSpec, Model
from spinekit.core.posture import Poses, neutral_poses
from spinekit.core.spatial import exp_so3_batch, rot_zxy, skew_batch
from spinekit.core.topology import spanning_tree

KINDS = ("constrained", "driven", "fdk")
_RANK_RTOL = 1e-9  # singular values below this fraction of the largest count as zero
_GS_RTOL = 1e-7  # a row whose residual after projection is below this is dependent


# ----------------------------------------------------------------------------- helpers


def measure_roles(joint: Joint) -> list[tuple[str, MeasureSpec | None]]:
    """(role, spec) for the six measures of a joint in MEASURES order. Measures the joint type
    constrains are "constrained" whatever the spec says; a missing spec is "free"."""
    specs = joint.measure_map
    out = []
    for name in MEASURES:
        spec = specs.get(name)
        if name in JOINT_CONSTRAINS[joint.type]:
            role = "constrained"
        elif spec is None:
            role = "free"
        else:
            role = spec.role
        out.append((role, spec))
    return out


def retract(poses: Poses, dq: np.ndarray) -> Poses:
    """Poses moved by the increment dq (6n,) = [δr (m), δθ (rad, world axes)] per body:
    r + δr, exp(δθ)·R."""
    d = dq.reshape(-1, 6)
    return Poses(poses.names, poses.r + d[:, :3], exp_so3_batch(d[:, 3:]) @ poses.R)


def _wrap(x):
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _origin(model: Model) -> str:
    return model.source or model.name or "<model>"


def _diag(model: Model, line: int, code: str, message: str, severity="error") -> Diagnostic:
    return Diagnostic(_origin(model), line or 0, code, message, severity)


# ----------------------------------------------------------------------------- system


@dataclass(frozen=True)
class RankReport:
    """Rank analysis of Φ_q at one posture.

    ``rank`` of the E × N Jacobian (N = 6·moving bodies); ``mobility`` = N − rank;
    ``selected`` equation indices of an independent row set (preference order: tree-joint
    constraints, drivers, FDK holders, loop-closing constraints); ``redundant`` names
    ("joint.measure") of the rows that repeat others; ``missing`` names of free measures
    whose driving would make the system determinate (plus messages for bodies no measure
    reaches)."""

    rank: int
    n_coords: int
    n_equations: int
    selected: tuple[int, ...]
    redundant: tuple[str, ...]
    missing: tuple[str, ...]
    unconnected: tuple[str, ...] = ()

    @property
    def mobility(self) -> int:
        return self.n_coords - self.rank


class KinematicSystem:
    """The equations of a model, compiled into index arrays (built once per model and kind set).

    ``kinds``: which measure roles give equations ("constrained", "driven", "fdk"). Equations
    are ordered by preference for the independent-row choice (see `RankReport`); their names
    are ``"joint.measure"``.
    """

    def __init__(self, model: Model, kinds: Sequence[str] = KINDS):
        self.model = model
        self.kinds = tuple(kinds)
        n = self.n = len(model.bodies)
        self.N = 6 * n
        idx = {b: i for i, b in enumerate(model.body_names)}
        idx[GROUND] = n
        joints = model.joints
        self.joint_names = tuple(j.name for j in joints)
        self.joint_index = {j.name: k for k, j in enumerate(joints)}
        J = len(joints)
        self.ia = np.array([idx[j.parent] for j in joints], dtype=int)
        self.ib = np.array([idx[j.child] for j in joints], dtype=int)
        self.oa = np.zeros((J, 3))
        self.ob = np.zeros((J, 3))
        self.Fa = np.tile(np.eye(3), (J, 1, 1))
        self.Fb = np.tile(np.eye(3), (J, 1, 1))
        for k, j in enumerate(joints):
            fa, fb = model.frame(j.parent, j.parent_frame), model.frame(j.child, j.child_frame)
            self.oa[k], self.Fa[k] = fa.origin, rot_zxy(fa.orientation)
            self.ob[k], self.Fb[k] = fb.origin, rot_zxy(fb.orientation)
        self.roles = [measure_roles(j) for j in joints]
        loops = set(spanning_tree(model).loop_joints) if J else set()
        groups: list[list[tuple[int, int, str, MeasureSpec | None]]] = [[], [], [], []]
        free = []
        for k, j in enumerate(joints):
            for m, (role, spec) in enumerate(self.roles[k]):
                if role in self.kinds:
                    g = {"constrained": 3 if j.name in loops else 0, "driven": 1, "fdk": 2}[role]
                    groups[g].append((k, m, role, spec))
                elif role in KINDS or role == "free":
                    free.append((k, m))
        eqs = [e for g in groups for e in g]
        self.eq_j = np.array([e[0] for e in eqs], dtype=int)
        self.eq_m = np.array([e[1] for e in eqs], dtype=int)
        self.eq_kind = tuple(e[2] for e in eqs)
        self.eq_spec = tuple(e[3] for e in eqs)
        self.eq_names = tuple(f"{joints[e[0]].name}.{MEASURES[e[1]]}" for e in eqs)
        self.eq_index = {name: i for i, name in enumerate(self.eq_names)}
        self.E = len(eqs)
        self.free = tuple(free)
        self.driven_rows = np.array([i for i, k in enumerate(self.eq_kind) if k == "driven"], int)
        self.fdk_rows = np.array([i for i, k in enumerate(self.eq_kind) if k == "fdk"], int)
        self.rot_rows = self.eq_m >= 3
        ar = np.arange(6)
        self._cols_a = 6 * self.ia[self.eq_j][:, None] + ar
        self._cols_b = 6 * self.ib[self.eq_j][:, None] + ar
        self._analysis: RankReport | None = None
        self._k302: list | None = None
        self._geometry_memo: list = []  # [(r, R, meas, JA, JB)], most recent last
        self._lu_memo: list = []  # [(A, lu_factor(A))], most recent last

    # -- geometry ---------------------------------------------------------------------

    def geometry(self, r: np.ndarray, R: np.ndarray):
        """Measures of every joint and their Jacobian blocks at poses (r (n,3), R (n,3,3)).

        Returns ``(m, JA, JB)``: m (J, 6) in MEASURES order (m, rad); JA, JB (J, 6, 6) with
        δm_j = JA_j·[δr, δθ]_parent + JB_j·[δr, δθ]_child (ground blocks unused).

        The last few results are remembered (compared by value, returned as copies): the FDK
        iterations ask again at the same poses for the end of a position solve, its start from
        the previous posture, the sensitivity and the reaction columns.
        """
        J = len(self.ia)
        if J == 0:
            return np.zeros((0, 6)), np.zeros((0, 6, 6)), np.zeros((0, 6, 6))
        r, R = np.asarray(r, dtype=float), np.asarray(R, dtype=float)
        for mr, mR, *out in reversed(self._geometry_memo):
            if _same(mr, r) and _same(mR, R):
                return tuple(x.copy() for x in out)
        out = self._geometry(r, R, J)
        self._geometry_memo = self._geometry_memo[-(_GEOMETRY_MEMO - 1):] + \
            [(np.array(r, float), np.array(R, float)) + tuple(x.copy() for x in out)]
        return out

    def lu_factor(self, A: np.ndarray):
        """``scipy.linalg.lu_factor(A)`` of a square block of Φ_q, remembered for the last few
        matrices (compared by value; the factors are shared, read-only): a position solve
        warm-started from a solved posture factors first the matrix that the sensitivity or the
        velocity analysis at that posture factored already."""
        memo = self._lu_memo
        for i in range(len(memo) - 1, -1, -1):
            key, lu = memo[i]
            if _same(key, A):
                self._lu_memo = memo[:i] + memo[i + 1:] + [memo[i]]
                return lu
        lu = sla.lu_factor(A, check_finite=False)
        for x in lu:  # shared between callers: nobody may change them in place
            x.flags.writeable = False
        self._lu_memo = memo[-(_LU_MEMO - 1):] + [(np.array(A, float), lu)]
        return lu

    def _geometry(self, r: np.ndarray, R: np.ndarray, J: int):
        """`geometry` computed (J > 0 joints)."""
        r_ext = np.concatenate([r, np.zeros((1, 3))])
        R_ext = np.concatenate([R, np.eye(3)[None]])
        Ra, Rb, ra, rb = R_ext[self.ia], R_ext[self.ib], r_ext[self.ia], r_ext[self.ib]
        ca = np.einsum("jik,jk->ji", Ra, self.oa)
        cb = np.einsum("jik,jk->ji", Rb, self.ob)
        pP, pC = ra + ca, rb + cb
        RPT = (Ra @ self.Fa).transpose(0, 2, 1)
        RC = Rb @ self.Fb
        t = np.einsum("jik,jk->ji", RPT, pC - pP)
        M = RPT @ RC
        b = np.arcsin(np.clip(M[:, 2, 1], -1.0, 1.0))
        c = np.arctan2(-M[:, 2, 0], M[:, 2, 2])
        a = np.arctan2(-M[:, 0, 1], M[:, 1, 1])
        meas = np.column_stack([t, a, b, c])
        sa, ca_, sb, cb_ = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
        Einv = np.zeros((J, 3, 3))  # inverse of spatial.cardan_rate_matrix
        Einv[:, 0, 0] = sa * sb / cb_
        Einv[:, 0, 1] = -ca_ * sb / cb_
        Einv[:, 0, 2] = 1.0
        Einv[:, 1, 0] = ca_
        Einv[:, 1, 1] = sa
        Einv[:, 2, 0] = -sa / cb_
        Einv[:, 2, 1] = ca_ / cb_
        G = Einv @ RPT
        JA = np.zeros((J, 6, 6))
        JB = np.zeros((J, 6, 6))
        JA[:, :3, :3] = -RPT
        JA[:, :3, 3:] = RPT @ skew_batch(pC - ra)
        JA[:, 3:, 3:] = -G
        JB[:, :3, :3] = RPT
        JB[:, :3, 3:] = -RPT @ skew_batch(cb)
        JB[:, 3:, 3:] = G
        return meas, JA, JB

    def jacobian(self, JA: np.ndarray, JB: np.ndarray, rows=None) -> np.ndarray:
        """Dense Φ_q (k × 6n) of the equations ``rows`` (indices; None = all) from the blocks."""
        rows = np.arange(self.E) if rows is None else np.asarray(rows, dtype=int)
        k = len(rows)
        ej, em = self.eq_j[rows], self.eq_m[rows]
        out = np.zeros((k, self.N + 6))
        rr = np.arange(k)[:, None]
        out[rr, self._cols_a[rows]] = JA[ej, em]
        out[rr, self._cols_b[rows]] += JB[ej, em]
        return out[:, : self.N]

    def joint_rates(self, JA: np.ndarray, JB: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Measure rates (J, 6) of every joint for body velocities v (6n,) = JA·v_a + JB·v_b."""
        ve = np.concatenate([v.reshape(-1, 6), np.zeros((1, 6))])
        return np.einsum("jkl,jl->jk", JA, ve[self.ia]) + np.einsum("jkl,jl->jk", JB, ve[self.ib])

    # -- targets ----------------------------------------------------------------------

    def targets(self, t: float, variables=None, fdk_values=None, fdk_default=None):
        """Right-hand sides (value, rate, accel), each (E,), of the equations at time t (s).

        ``fdk_values``: {(joint, measure) or "joint.measure": value}; FDK rows not listed take
        ``fdk_default`` (E,) (the values at the start posture)."""
        val, rate, acc = np.zeros(self.E), np.zeros(self.E), np.zeros(self.E)
        if len(self.driven_rows):
            var = resolve_variables(self.model, variables)
            for i in self.driven_rows:
                spec = self.eq_spec[i]
                val[i], rate[i], acc[i] = evaluate(spec.driver if spec else None, t, var)
        if len(self.fdk_rows):
            given = {}
            for key, x in (fdk_values or {}).items():
                given[key if isinstance(key, str) else f"{key[0]}.{key[1]}"] = float(x)
            for i in self.fdk_rows:
                name = self.eq_names[i]
                if name in given:
                    val[i] = given[name]
                elif fdk_default is not None:
                    val[i] = fdk_default[i]
        return val, rate, acc

    def residual(self, meas: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Φ (E,) = measure − target, rotation rows wrapped to (−π, π]."""
        res = meas[self.eq_j, self.eq_m] - target
        res[self.rot_rows] = _wrap(res[self.rot_rows])
        return res

    # -- rank ---------------------------------------------------------------------------

    def analyse(self, poses: Poses) -> RankReport:
        """Rank analysis of Φ_q at ``poses`` (see `RankReport`)."""
        meas, JA, JB = self.geometry(poses.r, poses.R)
        A = self.jacobian(JA, JB)
        N = self.N
        if self.E == 0 or N == 0:
            rank = 0
        else:
            s = np.linalg.svd(A, compute_uv=False)  # the singular values alone: the rank
            tol = _RANK_RTOL * max(s[0] if len(s) else 0.0, 1e-300)
            rank = int(np.sum(s > tol))
        selected, basis = _independent_rows(A, rank)
        sel = set(selected)
        redundant = tuple(self.eq_names[i] for i in range(self.E) if i not in sel)
        missing, unconnected = (), ()
        if rank < N:  # basis: orthonormal rows spanning the selected rows, i.e. the row space
            F = np.zeros((len(self.free), N + 6))  # the free measures' rows
            for r, (k, m) in enumerate(self.free):
                F[r, 6 * self.ia[k] + np.arange(6)] = JA[k, m]
                F[r, 6 * self.ib[k] + np.arange(6)] += JB[k, m]
            picked, basis = _greedy_rows(F[:, :N], N - rank, basis)
            missing = tuple(f"{self.joint_names[self.free[r][0]]}.{MEASURES[self.free[r][1]]}" for r in picked)
            if len(basis) < N:  # directions no joint measure reaches: name the bodies
                # ‖(I − BᵀB)·E_i‖² = 6 − ‖B·E_i‖² for orthonormal rows B and body i's columns E_i
                lost = [b for i, b in enumerate(self.model.body_names)
                        if 6.0 - float(np.sum(basis[:, 6 * i: 6 * i + 6] ** 2)) > 1e-12]
                unconnected = tuple(lost)
        return RankReport(rank, N, self.E, tuple(selected), redundant, missing, unconnected)


#: poses whose `KinematicSystem.geometry` is remembered, matrices whose LU factors are
_GEOMETRY_MEMO = 4
_LU_MEMO = 4


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """a and b hold the same bits (shape, dtype and every entry, so 0.0 ≠ −0.0); a strided
    sample first rejects most unequal pairs at a small fraction of the full comparison."""
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.size > 2000:
        every7 = (slice(None, None, 7),) * a.ndim
        if not (a[every7] == b[every7]).all():
            return False
    return np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()


def _lu(A: np.ndarray, kin: "KinematicSystem | None" = None):
    """LU factors of a square A, or None when A is (numerically) singular (through
    ``kin.lu_factor`` when ``kin`` is given)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sla.LinAlgWarning)
        try:
            lu = kin.lu_factor(A) if kin is not None else sla.lu_factor(A, check_finite=False)
        except (sla.LinAlgError, ValueError):
            return None
    dg = np.abs(np.diag(lu[0]))
    if not np.all(np.isfinite(lu[0])) or dg.min() < 1e-12 * dg.max():
        return None
    return lu


#: rows projected together in `_greedy_rows` (matrix products instead of one matrix–vector
#: product per row; the greedy choice inside a block stays row by row)
_GS_BLOCK = 64


def _greedy_rows(A: np.ndarray, limit: int, basis0: np.ndarray | None = None) -> tuple[list[int], np.ndarray]:
    """Rows of A independent of each other and of the orthonormal rows ``basis0`` (k0 × N),
    preferring earlier rows, until ``limit`` are chosen: (their indices, the orthonormal basis
    (k0 + chosen) × N of basis0 and them). Block Gram–Schmidt, twice orthogonalised: each block
    of rows is projected off the basis so far, then taken greedily row by row; a row whose
    residual is below `_GS_RTOL` of its norm is dependent."""
    N = A.shape[1]
    k0 = 0 if basis0 is None else len(basis0)
    basis = np.zeros((k0 + min(limit, A.shape[0]), N))
    if k0:
        basis[:k0] = basis0
    k, chosen = k0, []
    norms = np.linalg.norm(A, axis=1) if len(A) else np.zeros(0)
    for i0 in range(0, A.shape[0], _GS_BLOCK):
        if len(chosen) == limit:
            break
        B = np.array(A[i0:i0 + _GS_BLOCK], dtype=float)
        if k:
            Q = basis[:k]
            B -= (B @ Q.T) @ Q
            B -= (B @ Q.T) @ Q
        kb = k
        for j, res in enumerate(B):
            nrm = norms[i0 + j]
            if nrm == 0.0:
                continue
            if k > kb:  # the rows this block added
                Qb = basis[kb:k]
                res = res - Qb.T @ (Qb @ res)
                res -= Qb.T @ (Qb @ res)
            rn = np.linalg.norm(res)
            if rn > _GS_RTOL * nrm:
                basis[k] = res / rn
                chosen.append(i0 + j)
                k += 1
                if len(chosen) == limit:
                    break
    return chosen, basis[:k]


def _independent_rows(A: np.ndarray, rank: int) -> tuple[list[int], np.ndarray]:
    """Indices of ``rank`` independent rows of A, preferring earlier rows (`_greedy_rows`), and an
    orthonormal basis (rank × N) of their span; falls back to QR with column pivoting on Aᵀ if
    the greedy choice does not reach the SVD rank."""
    if rank == 0:
        return [], np.zeros((0, A.shape[1]))
    chosen, basis = _greedy_rows(A, rank)
    if len(chosen) == rank:
        return chosen, basis
    _, _, piv = sla.qr(A.T, pivoting=True, mode="economic")
    chosen = sorted(int(p) for p in piv[:rank])
    q, _ = np.linalg.qr(A[chosen].T)
    return chosen, q.T


def system(model: Model, kinds: Sequence[str] = KINDS) -> KinematicSystem:
    """The compiled `KinematicSystem` of a model (cached while the model is alive)."""
    return per_model(model, ("kinematics", tuple(kinds)), lambda: KinematicSystem(model, kinds))


# ----------------------------------------------------------------------------- results


@dataclass
class State:
    """Kinematic state of one frame.

    ``poses`` (body origins r (n,3) m, rotations R (n,3,3)); ``velocity`` (n, 6) = [v, ω]
    (m/s, rad/s) and ``acceleration`` (n, 6) = [a, ω̇] (m/s², rad/s²) of the body frame
    origins in world axes; ``measures``, ``measure_rates``, ``measure_accels`` (J, 6) for
    every joint in model order (MEASURES order; m, rad and their derivatives);
    ``converged``, ``iterations``, ``residual`` (max |Φ|, m or rad), ``worst`` ("joint.measure"
    of the largest |Φ|), ``warnings`` (Diagnostics such as K302)."""

    t: float
    poses: Poses
    velocity: np.ndarray
    acceleration: np.ndarray
    joint_names: tuple[str, ...]
    measures: np.ndarray
    measure_rates: np.ndarray
    measure_accels: np.ndarray
    converged: bool = True
    iterations: int = 0
    residual: float = 0.0
    worst: str = ""
    warnings: list = field(default_factory=list)
    fdk_values: dict = field(default_factory=dict)

    def _k(self, joint: str) -> int:
        return self.joint_names.index(joint)

    def measure(self, joint: str, name: str) -> float:
        """Value of one measure (m or rad)."""
        return float(self.measures[self._k(joint), MEASURES.index(name)])

    def rate(self, joint: str, name: str) -> float:
        """Time derivative of one measure (m/s or rad/s)."""
        return float(self.measure_rates[self._k(joint), MEASURES.index(name)])

    def accel(self, joint: str, name: str) -> float:
        """Second time derivative of one measure (m/s² or rad/s²)."""
        return float(self.measure_accels[self._k(joint), MEASURES.index(name)])

    def joint_measures(self) -> dict[str, np.ndarray]:
        """joint name → six measures (tx, ty, tz, rz, rx, ry) (m, rad)."""
        return {n: self.measures[k].copy() for k, n in enumerate(self.joint_names)}


@dataclass
class KinematicsResult:
    """A time series of `State` frames (``times`` in s) with the diagnostics of the run."""

    times: np.ndarray
    states: list[State]
    warnings: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.states)

    def __getitem__(self, i: int) -> State:
        return self.states[i]

    @property
    def converged(self) -> bool:
        return all(s.converged for s in self.states)

    def measure(self, joint: str, name: str) -> np.ndarray:
        """One measure over the frames (m or rad), shape (frames,)."""
        return np.array([s.measure(joint, name) for s in self.states])


# ----------------------------------------------------------------------------- solver


def _start_poses(model: Model, start) -> Poses:
    if start is None:
        return neutral_poses(model)
    if isinstance(start, State):
        return start.poses.copy()
    return start.copy()


def solve_positions(model: Model, t: float = 0.0, variables=None, *, fdk_values=None,
                    start: Poses | State | None = None, tol: float = 1e-12, max_iter: int = 30,
                    method: str = "auto", kin: KinematicSystem | None = None,
                    raise_on_failure: bool = True):
    """Newton–Raphson position analysis at time t (s).

    ``variables``: task variables name → (value, rate, accel) (SI); ``fdk_values``:
    {(joint, measure): value} for FDK measures (others held at their start values);
    ``start``: warm start (Poses or State; default the neutral posture); ``tol`` on max |Φ|
    (m, rad); ``method``: "auto" (LU on independent rows, fallback to least squares),
    "lstsq" (pivoted-QR least squares on all rows every step) or "numpy" (numpy.linalg.lstsq,
    SVD; the slow reference). Returns ``(poses, info)`` with info a dict (iterations,
    residual, worst, converged, warnings, report, fdk_default, target, geometry).
    Raises SpinekitError K301 (free measures), K303 (inconsistent), K304 (no convergence).
    """
    kin = kin or system(model)
    poses = _start_poses(model, start)
    notes: list[Diagnostic] = []
    meas, JA, JB = kin.geometry(poses.r, poses.R)
    fdk_default = meas[kin.eq_j, kin.eq_m].copy()
    target, rate, acc = kin.targets(t, variables, fdk_values, fdk_default)
    res = kin.residual(meas, target)
    if kin._analysis is None:
        rep = kin.analyse(poses)
        if rep.rank < min(kin.N, kin.E):  # (rank = E < N: too few equations anywhere, not a singular start)
            # the start may be a singular configuration (e.g. a loop left collinear by the
            # tree posture): assemble by minimum-norm Gauss–Newton and look again
            p2 = _newton(kin, poses, meas, JA, JB, res, target, None, "lstsq", tol, max_iter)[0]
            rep2 = kin.analyse(p2)
            if rep2.rank == kin.N:
                rep, poses = rep2, p2
                meas, JA, JB = kin.geometry(poses.r, poses.R)
                res = kin.residual(meas, target)
        kin._analysis = rep
    rep = kin._analysis
    if rep.rank < kin.N:
        raise SpinekitError(_k301(model, kin, rep))
    if rep.redundant:
        if kin._k302 is None:
            kin._k302 = _k302(model, kin, rep)
        notes.extend(kin._k302)
    sel = np.asarray(rep.selected, dtype=int)
    square = len(sel) == kin.N
    modes = ["lu", "lstsq"] if (method == "auto" and square) else \
        ["lstsq"] if method == "auto" else [method if method != "lu" or square else "lstsq"]
    it_total = 0
    for mode in modes:
        poses, meas, JA, JB, res, its, stalled = _newton(kin, poses, meas, JA, JB, res, target,
                                                         sel, mode, tol, max_iter)
        it_total += its
        if np.max(np.abs(res), initial=0.0) < tol:
            break
    err = float(np.max(np.abs(res), initial=0.0))
    worst = kin.eq_names[int(np.argmax(np.abs(res)))] if kin.E else ""
    converged = err < tol
    info = dict(iterations=it_total, residual=err, worst=worst, converged=converged,
                warnings=notes, report=rep, fdk_default=fdk_default,
                target=(target, rate, acc), geometry=(meas, JA, JB), selected=sel, mode=modes[-1])
    if not converged:
        diags = _k303(model, kin, res, tol) if stalled else [_k304(model, kin, res, it_total)]
        info["diagnostics"] = diags
        if raise_on_failure:
            raise SpinekitError(diags)
    return poses, info


def _newton(kin, poses, meas, JA, JB, res, target, sel, mode, tol, max_iter):
    """Newton iterations in one mode (on the selected rows for "lu", all rows otherwise).

    Returns the final iterate, the iteration count and whether it stalled at a least-squares
    stationary point with residual left (inconsistent equations)."""
    rows = sel if mode == "lu" else np.arange(kin.E)
    stalled = False
    its = 0
    while its < max_iter:
        r = res[rows]
        if np.max(np.abs(r), initial=0.0) < tol:
            break
        A = kin.jacobian(JA, JB, rows)
        if mode != "lu":
            g = np.linalg.norm(A.T @ r)
            if g <= 1e-10 * max(np.linalg.norm(A), 1.0) * np.linalg.norm(r):
                stalled = True  # Φ_qᵀΦ = 0 with Φ ≠ 0
                break
        if mode == "lu":
            lu = _lu(A, kin)
            if lu is None:
                break  # singular: the caller falls back to least squares
            dq = sla.lu_solve(lu, -r, check_finite=False)
        elif mode == "numpy":
            dq = np.linalg.lstsq(A, -r, rcond=None)[0]
        else:
            dq = sla.lstsq(A, -r, lapack_driver="gelsy", check_finite=False, cond=1e-10)[0]
        its += 1
        f0 = float(r @ r)
        alpha, accepted = 1.0, False
        for _ in range(8):  # backtracking on the squared residual of the rows in use
            trial = retract(poses, alpha * dq)
            m2, A2, B2 = kin.geometry(trial.r, trial.R)
            r2 = kin.residual(m2, target)
            if float(r2[rows] @ r2[rows]) < f0:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            stalled = mode != "lu"
            break
        poses, meas, JA, JB, res = trial, m2, A2, B2, r2
    else:
        if mode != "lu" and np.max(np.abs(res), initial=0.0) >= tol:
            A = kin.jacobian(JA, JB, rows)
            g = np.linalg.norm(A.T @ res[rows])
            stalled = g < 1e-6 * max(np.linalg.norm(A), 1.0) * np.linalg.norm(res[rows])
    return poses, meas, JA, JB, res, its, stalled


def _joint_line(model, name):
    return model.joint_map[name].line if name in model.joint_map else 0


def _k301(model, kin, rep) -> list[Diagnostic]:
    out = []
    by_joint: dict[str, list[str]] = {}
    for nm in rep.missing:
        by_joint.setdefault(nm.split(".")[0], []).append(nm)
    dof = rep.mobility
    for jn, names in by_joint.items():
        out.append(_diag(model, _joint_line(model, jn), "K301",
                         f"kinematically indeterminate: free measure(s) {', '.join(names)} "
                         f"(joint {jn!r}) are not driven, FDK or constrained "
                         f"({dof} undetermined degree(s) of freedom in the model)"))
    for b in rep.unconnected:
        out.append(_diag(model, model.body(b).line, "K301",
                         f"kinematically indeterminate: body {b!r} has motion that no joint "
                         "measure reaches (not connected to ground?)"))
    if not out:
        out.append(_diag(model, 0, "K301", f"kinematically indeterminate: rank of Φ_q is "
                         f"{rep.rank} < {rep.n_coords} coordinates"))
    return out


def _k302(model, kin, rep) -> list[Diagnostic]:
    names = rep.redundant
    first = names[0].split(".")[0]
    return [_diag(model, _joint_line(model, first), "K302",
                  f"{len(names)} redundant constraint(s): {', '.join(names)} repeat other "
                  "equations; where they agree with them (no K303) kinematics solves, but their "
                  "reactions are indeterminate unless elasticity resolves them", severity="warning")]


def _k303(model, kin, res, tol) -> list[Diagnostic]:
    big = np.abs(res)
    thr = max(tol, 1e-3 * float(big.max()))
    idx = [i for i in np.argsort(-big) if big[i] > thr]
    names = [kin.eq_names[i] for i in idx]
    first = names[0].split(".")[0] if names else ""
    detail = ", ".join(f"{kin.eq_names[i]} ({res[i]:.3g})" for i in idx[:12])
    return [_diag(model, _joint_line(model, first), "K303",
                  f"inconsistent constraints: {', '.join(names)} cannot all be satisfied "
                  f"(least-squares residuals {detail})")]


def _k304(model, kin, res, its) -> Diagnostic:
    i = int(np.argmax(np.abs(res)))
    name = kin.eq_names[i]
    return _diag(model, _joint_line(model, name.split(".")[0]), "K304",
                 f"position solve did not converge in {its} iterations: residual "
                 f"{abs(res[i]):.3g} at {name}")


class _LinearSolver:
    """Solves Φ_q x = b for consistent right-hand sides b (E,): LU on the independent rows
    ("lu"), pivoted-QR least squares ("lstsq") or numpy's SVD least squares ("numpy")."""

    def __init__(self, A_all: np.ndarray, sel: np.ndarray, mode: str, kin=None):
        self.A, self.sel, self.mode, self.lu = A_all, sel, mode, None
        if mode == "lu":
            self.lu = _lu(A_all[sel], kin)
            if self.lu is None:  # singular posture: least squares instead
                self.mode = "lstsq"

    def __call__(self, b: np.ndarray) -> np.ndarray:
        if self.mode == "lu":
            return sla.lu_solve(self.lu, b[self.sel], check_finite=False)
        if self.mode == "numpy":
            return np.linalg.lstsq(self.A, b, rcond=None)[0]
        return sla.lstsq(self.A, b, lapack_driver="gelsy", check_finite=False, cond=1e-10)[0]


def _fd_step(v: np.ndarray, length: float) -> float:
    vv = v.reshape(-1, 6)
    speed = max(float(np.max(np.abs(vv[:, :3]), initial=0.0)) / length,
                float(np.max(np.abs(vv[:, 3:]), initial=0.0)))
    return 0.0 if speed == 0.0 else 6e-6 / speed


def _length_scale(kin) -> float:
    pts = np.concatenate([kin.oa, kin.ob]) if len(kin.oa) else np.zeros((1, 3))
    return max(0.1, float(np.max(np.linalg.norm(pts, axis=1), initial=0.0)))


def solve_frame(model: Model, t: float = 0.0, variables=None, *, fdk_values=None,
                start: Poses | State | None = None, tol: float = 1e-12, max_iter: int = 30,
                method: str = "auto", velocities: bool = True, kin: KinematicSystem | None = None,
                raise_on_failure: bool = True) -> State:
    """Positions, velocities and accelerations of one frame at time t (s); returns a `State`.

    Arguments as `solve_positions`; ``velocities`` False skips the velocity and acceleration
    analysis (zeros). FDK measures are held (zero rate) at ``fdk_values`` or their start values.
    """
    kin = kin or system(model)
    poses, info = solve_positions(model, t, variables, fdk_values=fdk_values, start=start, tol=tol,
                                  max_iter=max_iter, method=method, kin=kin,
                                  raise_on_failure=raise_on_failure)
    meas, JA, JB = info["geometry"]  # at the final poses
    n, J = kin.n, len(kin.ia)
    vel = np.zeros(kin.N)
    accl = np.zeros(kin.N)
    mrate = np.zeros((J, 6))
    macc = np.zeros((J, 6))
    _, rate, acc = info["target"]
    if velocities and kin.N:
        sel = info["selected"]
        mode = "lu" if len(sel) == kin.N and method in ("auto", "lu") else \
            "numpy" if method == "numpy" else "lstsq"
        solve = _LinearSolver(kin.jacobian(JA, JB), sel, mode, kin)
        vel = solve(rate)
        mrate = kin.joint_rates(JA, JB, vel)
        h = _fd_step(vel, _length_scale(kin))
        quad = np.zeros((J, 6))  # (dΦ_q/dt)·v per joint measure
        if h > 0.0:
            pp, pm = retract(poses, h * vel), retract(poses, -h * vel)
            _, A1, B1 = kin.geometry(pp.r, pp.R)
            _, A2, B2 = kin.geometry(pm.r, pm.R)
            quad = (kin.joint_rates(A1, B1, vel) - kin.joint_rates(A2, B2, vel)) / (2.0 * h)
        gamma = acc - quad[kin.eq_j, kin.eq_m]
        accl = solve(gamma)
        macc = kin.joint_rates(JA, JB, accl) + quad
    fdk = {kin.eq_names[i]: float(meas[kin.eq_j[i], kin.eq_m[i]]) for i in kin.fdk_rows}
    return State(t=float(t), poses=poses, velocity=vel.reshape(n, 6),
                 acceleration=accl.reshape(n, 6), joint_names=kin.joint_names, measures=meas,
                 measure_rates=mrate, measure_accels=macc, converged=info["converged"],
                 iterations=info["iterations"], residual=info["residual"], worst=info["worst"],
                 warnings=list(info["warnings"]) + list(info.get("diagnostics", [])),
                 fdk_values=fdk)


def _variables_at(variables, k: int, t: float):
    if variables is None or isinstance(variables, Mapping):
        return variables
    if callable(variables):
        return variables(t)
    return variables[k]


def predict(state: State, dt: float) -> Poses:
    """Poses extrapolated from a solved state by dt (s): q ⊕ (v·dt + a·dt²/2)."""
    dq = (state.velocity * dt + 0.5 * state.acceleration * dt * dt).reshape(-1)
    return retract(state.poses, dq)


def solve_series(model: Model, times, variables: Mapping | Sequence | Callable | None = None, *,
                 fdk_values=None, start: Poses | State | None = None, tol: float = 1e-12,
                 max_iter: int = 30, method: str = "auto",
                 raise_on_failure: bool = True) -> KinematicsResult:
    """Solve every frame of a time series, warm-starting each from the previous one
    (extrapolated with its velocity and acceleration).

    ``times`` (frames,) in s; ``variables``: one mapping for all frames, a sequence of mappings
    (one per frame) or a callable t → mapping (name → (value, rate, accel), SI).
    """
    kin = system(model)
    times = np.atleast_1d(np.asarray(times, dtype=float))
    states: list[State] = []
    prev = start
    for k, t in enumerate(times):
        warm = prev
        if isinstance(prev, State) and states:
            warm = predict(prev, t - prev.t)
        st = solve_frame(model, t, _variables_at(variables, k, t), fdk_values=fdk_values,
                         start=warm, tol=tol, max_iter=max_iter, method=method, kin=kin,
                         raise_on_failure=raise_on_failure)
        if fdk_values is None and len(kin.fdk_rows):
            fdk_values = dict(st.fdk_values)  # keep the FDK measures where the first frame held them
        states.append(st)
        prev = st
    notes = list(states[0].warnings) if states else []
    return KinematicsResult(times, states, notes)


# ----------------------------------------------------------------------------- rank API


def _close(kin: KinematicSystem, poses: Poses) -> Poses | None:
    """``poses`` with the equations of ``kin`` (zero right-hand sides) closed by minimum-norm
    Gauss–Newton, or None if they cannot be closed (inconsistent model)."""
    zero = np.zeros(kin.E)
    meas, JA, JB = kin.geometry(poses.r, poses.R)
    res = kin.residual(meas, zero)
    p = poses
    for _ in range(30):
        if np.max(np.abs(res)) < 1e-12:
            return p
        A = kin.jacobian(JA, JB)
        p = retract(p, np.linalg.lstsq(A, -res, rcond=1e-10)[0])
        meas, JA, JB = kin.geometry(p.r, p.R)
        r2 = kin.residual(meas, zero)
        if np.linalg.norm(r2) > 0.999 * np.linalg.norm(res) and np.max(np.abs(r2)) >= 1e-12:
            return None
        res = r2
    return p if np.max(np.abs(res)) < 1e-12 else None


def rank_report(model: Model, poses: Poses | None = None, kinds: Sequence[str] = ("constrained",)
                ) -> RankReport:
    """Rank analysis of the equations of roles ``kinds`` at the neutral posture (or ``poses``).

    If the file's poses leave a loop open they are closed first (minimum-norm Gauss–Newton).
    A neutral posture can be singular (a four-bar at a dead point gains an instantaneous
    freedom), so the rank is also taken at a nearby assembled posture and the larger (generic)
    rank is reported."""
    kin = system(model, kinds)
    p0 = _start_poses(model, poses)
    if kin.E == 0:
        return kin.analyse(p0)
    closed = _close(kin, p0)
    rep = kin.analyse(closed if closed is not None else p0)
    if closed is not None and rep.rank < min(kin.N, kin.E):
        rng = np.random.default_rng(0)
        near = _close(kin, retract(closed, 1e-3 * rng.standard_normal(kin.N)))
        if near is not None:
            rep2 = kin.analyse(near)
            if rep2.rank > rep.rank:
                rep = rep2
    return rep


def mobility(model: Model, poses: Poses | None = None) -> int:
    """Degrees of freedom before drivers: 6·(moving bodies) − rank Φ_q of the constrained
    measures only (no drivers, no FDK), at the neutral posture (or ``poses``)."""
    return rank_report(model, poses).mobility


def redundant_constraints(model: Model, poses: Poses | None = None) -> list[str]:
    """Names ("joint.measure") of constrained measures that repeat others at the neutral
    posture; tree-joint constraints are kept in preference to loop-closing ones."""
    return list(rank_report(model, poses).redundant)


def joint_measures(model: Model, poses: Poses) -> dict[str, np.ndarray]:
    """joint name → six measures (tx, ty, tz, rz, rx, ry) (m, rad) at ``poses``."""
    kin = system(model)
    meas, _, _ = kin.geometry(poses.r, poses.R)
    return {n: meas[k].copy() for k, n in enumerate(kin.joint_names)}


def measure_jacobian(model: Model, poses: Poses, names: Sequence[str]) -> np.ndarray:
    """Jacobian (k × 6n) of the measures ``names`` ("joint.measure") w.r.t. the body increments
    (per body δr in m, then δθ in rad, world axes): rows of translations in m/m and m/rad, of
    rotations in rad/m and rad/rad."""
    kin = system(model)
    _, JA, JB = kin.geometry(poses.r, poses.R)
    N = kin.N
    out = np.zeros((len(names), N + 6))
    for row, nm in enumerate(names):
        jn, mn = nm.rsplit(".", 1)
        k, m = kin.joint_index[jn], MEASURES.index(mn)
        out[row, 6 * kin.ia[k] + np.arange(6)] = JA[k, m]
        out[row, 6 * kin.ib[k] + np.arange(6)] += JB[k, m]
    return out[:, :N]
