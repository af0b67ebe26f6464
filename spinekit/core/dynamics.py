"""Newton–Euler equilibrium assembly C·f = d and inverse dynamics without muscles
(DESIGN.md §4.2; docs/mechanics.md §6).

Per moving body i, six equations in world axes: force, and moment about the BODY FRAME
ORIGIN O_i (the reference point everywhere in spinekit). They are conjugate to the body
increments [δr, δθ] of `spinekit.core.kinematics`, so every column is a transposed Jacobian:

    Σ Q_applied + C_muscle·T + C_reaction·λ = Q_inertial

    Q_inertial = [m·a_c,  I·ω̇ + ω × I·ω + c × m·a_c]      (I world axes about the COM,
    a_c = a_O + ω̇ × c + ω × (ω × c),  c = R·com)           c from O to the COM)
    Q_gravity  = [m·g,    c × m·g]
    Q_load     = [F,      (R·p) × F + M]

C_muscle = −J_Lᵀ (one column per muscle, tension T ≥ 0 in N), C_reaction = Φ_qᵀ (one column per
constrained measure, per driven measure whose reaction is on — a motor — and per FDK
supplementary driver). λ is the generalized force conjugate to its measure (N along a
translation measure, N·m conjugate to a Cardan angle), acting on the child and, opposite, on
the parent. Hence ``C f = d`` with f = [T; λ] and d = Q_inertial − Q_applied (= −known forces).
Equations are named ``"body.Fx" … "body.Mz"``, reactions ``"joint.measure"``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from spinekit.core.cache import per_model
from spinekit.core.errors import Diagnostic, SpinekitError
from spinekit.core.kinematics import State, system
from spinekit.core.model import GROUND, MEASURES, Load, Model
from spinekit.core.paths import path_set
from spinekit.core.spatial import cross

EQUATIONS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


def equation_names(model: Model) -> tuple[str, ...]:
    """Names of the 6·n equilibrium equations: "body.Fx" … "body.Mz" in body order."""
    return tuple(f"{b}.{e}" for b in model.body_names for e in EQUATIONS)


@dataclass
class Equilibrium:
    """The linear equilibrium system C·f = d of one frame.

    ``C_muscle`` sparse (6n × m) = −J_Lᵀ (per newton of tension); ``C_reaction`` sparse
    (6n × r) = Φ_qᵀ of the reaction measures; ``d`` (6n,) in N and N·m; names of muscles,
    reactions ("joint.measure"), equations ("body.Fx"); ``reaction_kinds`` per reaction
    ("constrained", "motor" or "fdk")."""

    C_muscle: sp.csc_matrix
    C_reaction: sp.csc_matrix
    d: np.ndarray
    muscle_names: tuple[str, ...]
    reaction_names: tuple[str, ...]
    equation_names: tuple[str, ...]
    reaction_kinds: tuple[str, ...]
    strengths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    muscle_data: dict = field(default_factory=dict)  # per-muscle arrays for weighted criteria: "volume" (m³)
    source: str = ""  # the model's file, where the recruitment's problems (R5xx) are reported

    @property
    def C(self) -> sp.csc_matrix:
        """[C_muscle, C_reaction] (6n × (m + r))."""
        return sp.hstack([self.C_muscle, self.C_reaction], format="csc")

    @property
    def unknown_names(self) -> tuple[str, ...]:
        return self.muscle_names + self.reaction_names

    def residual(self, muscle_forces=None, reactions=None) -> np.ndarray:
        """C·f − d (6n,) in N / N·m for muscle forces (m,) and reactions (r,) (None = 0)."""
        out = -self.d.copy()
        if muscle_forces is not None and self.C_muscle.shape[1]:
            out += self.C_muscle @ np.asarray(muscle_forces, float)
        if reactions is not None and self.C_reaction.shape[1]:
            out += self.C_reaction @ np.asarray(reactions, float)
        return out


# ----------------------------------------------------------------------------- structure


class _Structure:
    """Per-model arrays for fast assembly: mass properties and reaction index maps."""

    def __init__(self, model: Model, motors):
        kin = self.kin = system(model)
        n = self.n = len(model.bodies)
        self.mass = np.array([b.mass for b in model.bodies], dtype=float)
        self.com = np.array([b.com for b in model.bodies], dtype=float).reshape(n, 3)
        self.inertia = np.array([b.inertia_matrix for b in model.bodies]).reshape(n, 3, 3)
        self.eq_names = equation_names(model)
        on = set()
        if motors not in (None, "all", "none") and not isinstance(motors, str):
            on = set(motors)
        unknown = on - {f"{j.name}.{MEASURES[m]}" for k, j in enumerate(model.joints)
                        for m, (role, _) in enumerate(kin.roles[k]) if role == "driven"}
        if unknown:
            raise ValueError(f"motors names measures that are not driven: {', '.join(sorted(unknown))}")
        rj, rm, kinds, names = [], [], [], []
        for k, j in enumerate(model.joints):
            for m, (role, spec) in enumerate(kin.roles[k]):
                name = f"{j.name}.{MEASURES[m]}"
                if role == "constrained":
                    kind = "constrained"
                elif role == "fdk":
                    kind = "fdk"
                elif role == "driven" and (motors == "all" or name in on or
                                           (motors is None and spec is not None and spec.reaction)):
                    kind = "motor"
                else:
                    continue
                rj.append(k)
                rm.append(m)
                kinds.append(kind)
                names.append(name)
        self.rj = np.array(rj, dtype=int)
        self.rm = np.array(rm, dtype=int)
        self.kinds = tuple(kinds)
        self.names = tuple(names)
        r = len(rj)
        ia, ib = kin.ia[self.rj], kin.ib[self.rj]
        rows = np.concatenate([6 * ia[:, None] + np.arange(6), 6 * ib[:, None] + np.arange(6)], axis=1)
        cols = np.repeat(np.arange(r), 12).reshape(r, 12)
        keep = (rows < 6 * n).reshape(-1)
        self._keep = keep
        self._rows = rows.reshape(-1)[keep]
        self._cols = cols.reshape(-1)[keep]


def _structure(model: Model, motors) -> _Structure:
    mkey = motors if motors is None or isinstance(motors, str) else tuple(sorted(motors))
    return per_model(model, ("equilibrium", mkey), lambda: _Structure(model, motors))


# ----------------------------------------------------------------------------- known forces


def inertial_forces(model: Model, state: State) -> np.ndarray:
    """Q_inertial (n, 6) = [m·a_c, I·ω̇ + ω×I·ω + c×m·a_c] per body (N, N·m about the origin)."""
    st = _structure(model, None)
    R = state.poses.R
    c = np.einsum("nij,nj->ni", R, st.com)
    Iw = R @ st.inertia @ R.transpose(0, 2, 1)
    w, wd, a0 = state.velocity[:, 3:], state.acceleration[:, 3:], state.acceleration[:, :3]
    ac = a0 + cross(wd, c) + cross(w, cross(w, c))
    F = st.mass[:, None] * ac
    Iw_w = np.einsum("nij,nj->ni", Iw, w)
    M = np.einsum("nij,nj->ni", Iw, wd) + cross(w, Iw_w) + cross(c, F)
    return np.concatenate([F, M], axis=1)


def gravity_forces(model: Model, poses) -> np.ndarray:
    """Q_gravity (n, 6) = [m·g, c × m·g] per body (N, N·m about the origin)."""
    st = _structure(model, None)
    c = np.einsum("nij,nj->ni", poses.R, st.com)
    F = st.mass[:, None] * np.asarray(model.gravity, dtype=float)
    return np.concatenate([F, cross(c, F)], axis=1)


def load_forces(model: Model, poses, loads: Sequence[Load]) -> np.ndarray:
    """Generalized forces (n, 6) of external loads: [F, (R·p) × F + M] (N, N·m; loads on
    ground are ignored). ``Load.frame`` "body" gives force and moment in body axes."""
    n = len(model.bodies)
    out = np.zeros((n, 6))
    for ld in loads:
        if ld.body == GROUND:
            continue
        i = poses.index(ld.body)
        R = poses.R[i]
        F, M = np.asarray(ld.force, float), np.asarray(ld.moment, float)
        if ld.frame == "body":
            F, M = R @ F, R @ M
        out[i, :3] += F
        out[i, 3:] += cross(R @ np.asarray(ld.point, float), F) + M
    return out


def _elastic(model, state, elastic) -> np.ndarray | None:
    if elastic is None:
        return None
    q = elastic(model, state) if callable(elastic) else elastic
    return np.asarray(q, dtype=float).reshape(-1)


def known_forces(model: Model, state: State, extra_loads: Sequence[Load] = (),
                 elastic: np.ndarray | Callable | None = None) -> np.ndarray:
    """Known generalized forces (6n,) in N, N·m about the body origins: gravity + model loads
    + ``extra_loads`` + elastic − inertial. ``elastic``: generalized forces (6n,) or a callable
    (model, state) → (6n,) acting on the bodies (e.g. from spinekit's elastic elements)."""
    q = gravity_forces(model, state.poses) - inertial_forces(model, state)
    q += load_forces(model, state.poses, tuple(model.loads) + tuple(extra_loads))
    q = q.reshape(-1)
    el = _elastic(model, state, elastic)
    if el is not None:
        q = q + el
    return q


# ----------------------------------------------------------------------------- assembly


def reaction_columns(model: Model, state_or_poses, motors=None) -> tuple[sp.csc_matrix, tuple, tuple]:
    """C_reaction (6n × r) = Φ_qᵀ of the reaction measures, their names and kinds.

    ``motors``: None (driven measures with ``reaction`` True), "all" (every driven measure),
    "none", or a collection of driven "joint.measure" names: exactly those get a motor (their
    ``reaction`` flags are not read). Constrained and FDK measures always have their columns."""
    st = _structure(model, motors)
    poses = getattr(state_or_poses, "poses", state_or_poses)
    _, JA, JB = st.kin.geometry(poses.r, poses.R)
    data = np.concatenate([JA[st.rj, st.rm], JB[st.rj, st.rm]], axis=1).reshape(-1)[st._keep]
    C = sp.csc_matrix((data, (st._rows, st._cols)), shape=(6 * st.n, len(st.rj)))
    return C, st.names, st.kinds


def muscle_data_fields(model: Model, muscles: Sequence[str] | None = None) -> dict[str, list]:
    """The per-muscle quantities the assembly hands weighted criteria (``Equilibrium.muscle_data``),
    key → value per muscle of ``muscles`` (default all) with None where a muscle lacks it:
    ``"volume"`` (m³). `assemble` passes a key only when every muscle has it; the study checks a
    criterion's ``weight`` against these before any frame (`Criterion.check_weights`)."""
    names = tuple(m.name for m in model.muscles) if muscles is None else tuple(muscles)
    return {"volume": [model.muscle_map[m].volume for m in names]}


def assemble(model: Model, state: State, *, muscles: Sequence[str] | bool | None = None,
             motors=None, extra_loads: Sequence[Load] = (),
             elastic: np.ndarray | Callable | None = None) -> Equilibrium:
    """The equilibrium system C·f = d at a kinematic `State`.

    ``muscles``: None/True = all muscles, False = none, or a list of names; ``motors`` as in
    `reaction_columns`; ``extra_loads``: task `Load`s; ``elastic``: known elastic generalized
    forces (6n,) or callable (model, state) → (6n,). Shapes: C_muscle (6n × m), C_reaction
    (6n × r), d (6n,)."""
    n = len(model.bodies)
    Cr, rnames, rkinds = reaction_columns(model, state, motors)
    if muscles is False or (muscles is not None and not isinstance(muscles, bool) and not muscles):
        Cm = sp.csc_matrix((6 * n, 0))
        mnames: tuple = ()
        strengths = np.zeros(0)
    else:
        sel = None if muscles in (None, True) else list(muscles)
        paths = path_set(model, sel).evaluate(state.poses)
        Cm = (-paths.jacobian.T).tocsc()
        mnames = paths.names
        strengths = np.array([model.muscle_map[m].strength for m in mnames], dtype=float)
    fields = muscle_data_fields(model, mnames)
    data = {k: np.array(v, dtype=float) for k, v in fields.items() if mnames and all(x is not None for x in v)}
    d = -known_forces(model, state, extra_loads, elastic)
    return Equilibrium(Cm, Cr, d, mnames, rnames, equation_names(model), rkinds, strengths, data,
                       model.source or model.name)


# ----------------------------------------------------------------------------- inverse dynamics


@dataclass
class InverseDynamics:
    """Reactions of one frame: ``reactions`` "joint.measure" → generalized force (N for
    translations, N·m conjugate to Cardan angles) for every reaction column; ``motors`` the
    driven ones; ``residual`` max |C·f − d| (N or N·m) at ``worst``; ``indeterminate``
    reactions that redundant constraints leave undetermined (the minimum-norm values are
    reported); ``equilibrium`` the assembled system; ``vector`` f (r,), the reactions in the order of
    ``equilibrium``'s columns (N, N·m)."""

    reactions: dict[str, float]
    motors: dict[str, float]
    residual: float
    worst: str
    indeterminate: tuple[str, ...]
    equilibrium: Equilibrium
    vector: np.ndarray
    warnings: list = field(default_factory=list)

    def __getitem__(self, name: str) -> float:
        return self.reactions[name]


def _unit(eq: str) -> str:
    return "N" if eq.rsplit(".", 1)[1].startswith("F") else "N·m"


def inverse_dynamics(model: Model, state: State, *, motors="all", extra_loads: Sequence[Load] = (),
                     elastic: np.ndarray | Callable | None = None, rtol: float = 1e-9,
                     atol: float = 1e-9) -> InverseDynamics:
    """Joint moments and reactions without muscles: least squares on C_reaction·λ = d.

    ``motors`` "all" (default) puts a motor on every driven measure (see `reaction_columns`).
    A residual above ``atol + rtol·max(1, |d|∞)`` raises SpinekitError R501 naming the worst
    equation ("equilibrium residual X N at body.Fy"). Returns `InverseDynamics`."""
    eq = assemble(model, state, muscles=False, motors=motors, extra_loads=extra_loads,
                  elastic=elastic)
    C, d = eq.C_reaction, eq.d
    r = C.shape[1]
    indeterminate: tuple[str, ...] = ()
    if r == 0:
        lam = np.zeros(0)
    else:
        Cd = C.toarray()
        lam = None
        if C.shape[0] == r:
            try:
                lu = sla.lu_factor(Cd, check_finite=False)
                dg = np.abs(np.diag(lu[0]))
                if dg.min() > 1e-12 * dg.max():
                    lam = sla.lu_solve(lu, d, check_finite=False)
            except (sla.LinAlgError, ValueError):
                lam = None
        if lam is None:
            lam = sla.lstsq(Cd, d, lapack_driver="gelsd", cond=1e-12, check_finite=False)[0]
            _, s, Vt = np.linalg.svd(Cd, full_matrices=True)
            rank = int(np.sum(s > 1e-10 * max(s[0], 1e-300))) if len(s) else 0
            if rank < r:
                null = Vt[rank:]
                involved = np.linalg.norm(null, axis=0) > 1e-8
                indeterminate = tuple(nm for nm, f in zip(eq.reaction_names, involved) if f)
    res = eq.residual(None, lam) if r else -d
    k = int(np.argmax(np.abs(res))) if len(res) else 0
    err = float(np.abs(res[k])) if len(res) else 0.0
    worst = eq.equation_names[k] if len(res) else ""
    if err > atol + rtol * max(1.0, float(np.max(np.abs(d), initial=0.0))):
        raise SpinekitError(Diagnostic(
            model.source or model.name, 0, "R501",
            f"equilibrium residual {err:.3g} {_unit(worst)} at {worst}: the reactions "
            f"({', '.join(sorted(set(eq.reaction_kinds))) or 'none'}) cannot balance the "
            "known forces and no muscle can help: add muscles that act about it, switch a driver's "
            "reaction on (reaction=\"on\", or motors='all' in Python) or constrain it"))
    reactions = {nm: float(x) for nm, x in zip(eq.reaction_names, lam)}
    motors_out = {nm: reactions[nm] for nm, kd in zip(eq.reaction_names, eq.reaction_kinds)
                  if kd in ("motor", "fdk")}
    warnings = []
    if indeterminate:
        warnings.append(Diagnostic(model.source or model.name, 0, "K302",
                                   f"reactions indeterminate (redundant constraints): "
                                   f"{', '.join(indeterminate)}; minimum-norm values reported",
                                   "warning"))
    return InverseDynamics(reactions, motors_out, err, worst, indeterminate, eq, lam, warnings)


def inverse_dynamics_series(model: Model, states: Sequence[State], **kw) -> list[InverseDynamics]:
    """`inverse_dynamics` for every state of a series (e.g. ``KinematicsResult.states``)."""
    return [inverse_dynamics(model, s, **kw) for s in states]
