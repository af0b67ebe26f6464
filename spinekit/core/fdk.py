"""Shared pieces of the force-dependent-kinematics (FDK) solvers (docs/fdk.md).

An FDK measure (a joint measure with ``role="fdk"``) is held by a supplementary driver during
kinematics; its reaction λ_k (N along a translation, N·m conjugate to a Cardan angle) is the
*residual*: the generalized force that the elastic elements, muscles and loads leave unbalanced
in that direction. FDK finds the measure values m at which every residual is below tolerance.

This module holds what both FDK solvers (``fdk``: iterative, ``fdk-concurrent``: one convex
program per linearisation) share:

- `fdk_measures`: the FDK measures of a model (names ``"joint.measure"`` in kinematic-equation
  order, rotation flags, per-measure tolerances from the model file);
- `FDKSettings` / `resolve_settings`: the settings of one frame from solver options and study
  settings (``FrameInput.settings``), with their defaults;
- `Sensitivity` / `sensitivity`: the kinematic sensitivity S = dq/dm (6n × k) of the body
  increments to the FDK measures, from Φ_q·S = E_fdk (every other equation held), its
  factorisation re-used for the reduced stiffness K_m = Sᵀ·K·S;
- `projected_residual`: Sᵀ·(d − C_muscle·f), the FDK residual for *given* muscle forces at
  any posture (equal to the supplementary reactions at a recruited posture, since
  Sᵀ·C_reaction·λ = λ_fdk);
- `newton_step` (with the singular-stiffness check F602), `limit_step` (step limit),
  `nonconvergence` (F601) and helpers for the diagnostics.

Units: SI (m, rad, N, N·m).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from spinekit.core.cache import per_model
from spinekit.core.errors import Diagnostic, SpinekitError

__all__ = ["FDKMeasures", "FDKSettings", "Sensitivity", "fdk_measures", "resolve_settings",
           "sensitivity", "projected_residual", "newton_step", "limit_step", "singular_measures",
           "nonconvergence", "residual_text", "TRANSLATION_TOLERANCE", "ROTATION_TOLERANCE", "MIN_TOLERANCE",
           "MAX_STEP_TRANSLATION", "MAX_STEP_ROTATION", "FDK_SETTINGS"]

#: default residual tolerance of an FDK translation without ``tolerance`` in the model (N)
TRANSLATION_TOLERANCE = 1.0
#: default residual tolerance of an FDK rotation without ``tolerance`` in the model (N·m)
ROTATION_TOLERANCE = 0.01
#: smallest FDK tolerance an option or setting may ask for (N or N·m): the equilibrium accuracy
#: of one recruitment inside the iterations (`FDKSolver.recruitment_tolerance`)
MIN_TOLERANCE = 1e-4
#: default largest change of an FDK translation in one Newton step (m)
MAX_STEP_TRANSLATION = 0.005
#: default largest change of an FDK rotation in one Newton step (rad, ≈ 5.7°)
MAX_STEP_ROTATION = 0.1

JACOBIANS = ("elastic", "broyden", "fd")
#: the study settings `resolve_settings` reads (besides ``on_nonconvergence``, the study's own)
FDK_SETTINGS = frozenset({"fdk_tolerance", "fdk_max_iterations", "fdk_max_step", "fdk_line_search",
                          "fdk_jacobian", "fdk_inner_iterations"})


# ----------------------------------------------------------------------------- measures


@dataclass(frozen=True)
class FDKMeasures:
    """The FDK measures of a model: ``names`` ("joint.measure", kinematic-equation order),
    ``rows`` their equation indices in `spinekit.core.kinematics.system(model)`, ``rotation``
    (k,) bool, ``model_tolerance`` (k,) the file's ``tolerance`` (NaN where not given),
    ``lines`` (k,) source lines of the joints (for diagnostics)."""

    names: tuple[str, ...]
    rows: np.ndarray
    rotation: np.ndarray
    model_tolerance: np.ndarray
    lines: tuple[int, ...]

    @property
    def k(self) -> int:
        """Number of FDK measures."""
        return len(self.names)

    def unit(self, i: int) -> str:
        """Unit of measure ``i``'s residual: "N" (translation) or "N·m" (rotation)."""
        return "N·m" if self.rotation[i] else "N"

    def index(self, name: str) -> int:
        """Position of ``name`` ("joint.measure") among the FDK measures."""
        return self.names.index(name)


def neutral_fdk_values(model) -> dict:
    """{(joint, measure): value} of every FDK measure in the neutral posture (m, rad)."""
    from spinekit.core.kinematics import joint_measures
    from spinekit.core.model import MEASURES
    from spinekit.core.posture import neutral_poses

    def build():
        meas = joint_measures(model, neutral_poses(model))
        return {(j.name, m.name): float(meas[j.name][MEASURES.index(m.name)])
                for j in model.joints for m in j.measures if m.role == "fdk"}

    return per_model(model, "neutral-fdk", build)


def fdk_measures(model) -> FDKMeasures:
    """The `FDKMeasures` of ``model`` (cached while the model is alive)."""
    return per_model(model, "fdk_measures", lambda: _fdk_measures(model))


def _fdk_measures(model) -> FDKMeasures:
    from spinekit.core.kinematics import system

    kin = system(model)
    rows = np.asarray(kin.fdk_rows, dtype=int)
    names = tuple(kin.eq_names[i] for i in rows)
    rot = np.array([kin.eq_m[i] >= 3 for i in rows], dtype=bool)
    tol = np.array([np.nan if kin.eq_spec[i] is None or kin.eq_spec[i].tolerance is None
                    else float(kin.eq_spec[i].tolerance) for i in rows])
    lines = tuple(model.joint_map[nm.rsplit(".", 1)[0]].line for nm in names)
    return FDKMeasures(names, rows, rot, tol, lines)


# ----------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class FDKSettings:
    """Settings of one FDK frame (resolved; see `resolve_settings`).

    ``tolerance`` (k,) per measure (N or N·m); ``max_iterations`` residual evaluations
    (recruitments) per frame; ``max_step`` (m) and ``max_step_rotation`` (rad): the largest
    change of one measure in one Newton step (the whole step is scaled down, keeping its
    direction); ``line_search``: backtracking when a step does not reduce the residual;
    ``on_nonconvergence`` "error" or "warn"; ``jacobian`` "elastic" (Sᵀ·K·S), "broyden"
    (Sᵀ·K·S corrected by secant updates with the muscles re-recruited) or "fd" (finite
    differences of the whole residual map, muscles re-recruited); ``inner_iterations``:
    Newton steps with the muscle forces held between two recruitments (0: one step per
    recruitment, the plain method of Andersen et al. 2011); ``hold`` (k,) bool or None: measures
    that keep their start values (zero in every Newton step; the reduced solves of the
    partitioned search of `fdk`, which give them an infinite tolerance)."""

    tolerance: np.ndarray
    max_iterations: int = 40
    max_step: float = MAX_STEP_TRANSLATION
    max_step_rotation: float = MAX_STEP_ROTATION
    line_search: bool = True
    on_nonconvergence: str = "error"
    jacobian: str = "broyden"
    inner_iterations: int = 10
    hold: np.ndarray | None = None

    def step_limits(self, measures: FDKMeasures) -> np.ndarray:
        """(k,) largest change per step of each measure (m or rad)."""
        return np.where(measures.rotation, self.max_step_rotation, self.max_step)


def _bad(source: str, message: str) -> SpinekitError:
    return SpinekitError(Diagnostic(source, 0, "F603", message))


def _as_float(value, what: str, source: str, positive: bool = True) -> float:
    try:
        x = float(str(value).strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        raise _bad(source, f"{what}: expected a number, got {value!r}") from None
    if not math.isfinite(x) or (positive and x <= 0):
        raise _bad(source, f"{what}: expected a positive number, got {value!r}")
    return x


def _as_bool(value, what: str, source: str) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    from spinekit.core.protocols import parse_bool

    try:
        return parse_bool(str(value))
    except ValueError:
        raise _bad(source, f"{what}: expected true or false, got {value!r}") from None


def _as_int(value, what: str, source: str, minimum: int = 0) -> int:
    try:
        x = float(str(value).strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        raise _bad(source, f"{what}: expected an integer, got {value!r}") from None
    if not x.is_integer() or x < minimum:
        raise _bad(source, f"{what}: expected an integer ≥ {minimum}, got {value!r}")
    return int(x)


def _as_tolerance(value, what: str, source: str) -> float:
    x = _as_float(value, what, source)
    if x < MIN_TOLERANCE:
        raise _bad(source, f"{what}: expected a tolerance ≥ {MIN_TOLERANCE:g} (N or N·m: the accuracy of a "
                           f"recruitment), got {value!r}")
    return x


def _tolerances(measures: FDKMeasures, given, what: str, source: str) -> np.ndarray:
    """Per-measure tolerances: the model's ``tolerance`` or the defaults, overridden by
    ``given`` (a number for every measure, or a mapping of measure names and the group keys
    "translation", "rotation", "*")."""
    tol = np.where(measures.rotation, ROTATION_TOLERANCE, TRANSLATION_TOLERANCE)
    have = np.isfinite(measures.model_tolerance)
    tol = np.where(have, measures.model_tolerance, tol)
    if given is None:
        return tol
    if isinstance(given, Mapping):
        items = dict(given)
        known = set(measures.names) | {"translation", "rotation", "*"}
        unknown = [k for k in items if k not in known]
        if unknown:
            raise _bad(source, f"fdk_tolerance names unknown FDK measure(s) {', '.join(map(str, unknown))}; "
                       f"use 'joint.measure' names, 'translation', 'rotation' or '*'")
        if "*" in items:
            tol = np.full(measures.k, _as_tolerance(items["*"], "fdk_tolerance['*']", source))
        for key, sel in (("translation", ~measures.rotation), ("rotation", measures.rotation)):
            if key in items:
                tol = np.where(sel, _as_tolerance(items[key], f"fdk_tolerance['{key}']", source), tol)
        for i, nm in enumerate(measures.names):
            if nm in items:
                tol[i] = _as_tolerance(items[nm], f"fdk_tolerance['{nm}']", source)
        return tol
    return np.full(measures.k, _as_tolerance(given, what, source))


def _max_steps(given, default: tuple[float, float], source: str) -> tuple[float, float]:
    if given is None:
        return default
    if isinstance(given, Mapping):
        t = given.get("translation", default[0])
        r = given.get("rotation", default[1])
        return (_as_float(t, "fdk_max_step['translation']", source),
                _as_float(r, "fdk_max_step['rotation']", source))
    if isinstance(given, str) and "," in given:
        given = [p for p in given.split(",")]
    if isinstance(given, (list, tuple, np.ndarray)):
        if len(given) != 2:
            raise _bad(source, f"fdk_max_step: expected one number or two (m, rad), got {given!r}")
        return (_as_float(given[0], "fdk_max_step (translation, m)", source),
                _as_float(given[1], "fdk_max_step (rotation, rad)", source))
    x = _as_float(given, "fdk_max_step", source)
    return (x, x)


def resolve_settings(measures: FDKMeasures, options: Mapping, settings: Mapping | None,
                     source: str = "<settings>") -> FDKSettings:
    """`FDKSettings` of a frame: study ``settings`` (``FrameInput.settings``) override solver
    ``options`` (constructor options), which override the defaults.

    Settings keys: ``fdk_tolerance`` (number or mapping, see docs/fdk.md), ``fdk_max_iterations``,
    ``fdk_max_step`` (a number used for both, or (m, rad)), ``fdk_line_search``,
    ``on_nonconvergence`` ("error" | "warn"), ``fdk_jacobian``, ``fdk_inner_iterations``.
    Option keys: ``tolerance``, ``max_iterations``, ``max_step`` (m), ``max_step_rotation``
    (rad), ``line_search``, ``on_nonconvergence``, ``jacobian``, ``inner_iterations``.
    Bad values raise F603."""
    s = dict(settings or {})
    o = dict(options or {})

    def pick(setting: str, option: str, default):
        """(value, the name an F603 gives it): the study setting, else the solver option."""
        if setting in s:
            return s[setting], setting
        return o.get(option, default), f"solver option {option}"

    tol = _tolerances(measures, *pick("fdk_tolerance", "tolerance", None), source)
    it = _as_int(*pick("fdk_max_iterations", "max_iterations", 40), source, 1)
    step_t = _as_float(o.get("max_step", MAX_STEP_TRANSLATION), "solver option max_step", source)
    step_r = _as_float(o.get("max_step_rotation", MAX_STEP_ROTATION), "solver option max_step_rotation", source)
    if "fdk_max_step" in s:
        step_t, step_r = _max_steps(s["fdk_max_step"], (step_t, step_r), source)
    ls = _as_bool(*pick("fdk_line_search", "line_search", True), source)
    onc, what = pick("on_nonconvergence", "on_nonconvergence", "error")
    onc = str(onc).strip().lower()
    if onc not in ("error", "warn"):
        raise _bad(source, f"{what}: expected 'error' or 'warn', got {onc!r}")
    jac, what = pick("fdk_jacobian", "jacobian", "broyden")
    jac = str(jac).strip().lower()
    if jac not in JACOBIANS:
        raise _bad(source, f"{what}: expected one of {', '.join(JACOBIANS)}, got {jac!r}")
    inner = _as_int(*pick("fdk_inner_iterations", "inner_iterations", 10), source, 0)
    return FDKSettings(tol, it, step_t, step_r, ls, onc, jac, inner)


# ----------------------------------------------------------------------------- sensitivity


@dataclass
class Sensitivity:
    """Kinematic sensitivity S = dq/dm (6n × k) of the body increments [δr, δθ] to the FDK
    measures, with every other kinematic equation (constraints, drivers) held: Φ_q·S = E_fdk.
    For a translation measure S moves the child side of the joint by the parent frame's axis;
    for a rotation, about the Cardan axis (closed loops follow)."""

    S: np.ndarray

    def reduced(self, K: np.ndarray) -> np.ndarray:
        """Sᵀ·K·S (k × k) of a stiffness K (6n × 6n; N/m, N·m/rad): the stiffness felt by the k
        FDK measures (N/m, N·m/rad)."""
        return self.S.T @ (K @ self.S)

    def project(self, Q: np.ndarray) -> np.ndarray:
        """Sᵀ·Q (k,): the generalized force conjugate to the FDK measures of body forces Q."""
        return self.S.T @ Q


def sensitivity(model, poses, measures: FDKMeasures | None = None) -> Sensitivity:
    """`Sensitivity` (S: 6n × k, n bodies, k FDK measures) at ``poses`` (Poses or State): LU on the independent rows of Φ_q when the
    kinematics is determinate, rank-revealing least squares otherwise."""
    from spinekit.core.kinematics import system

    poses = getattr(poses, "poses", poses)
    kin = system(model)
    measures = measures or fdk_measures(model)
    k = measures.k
    _, JA, JB = kin.geometry(poses.r, poses.R)
    A = kin.jacobian(JA, JB)
    rhs = np.zeros((kin.E, k))
    rhs[measures.rows, np.arange(k)] = 1.0
    rep = kin._analysis
    S = None
    if rep is not None and len(rep.selected) == kin.N:
        sel = np.asarray(rep.selected, dtype=int)
        if set(measures.rows.tolist()) <= set(sel.tolist()):
            try:
                lu = kin.lu_factor(A[sel])
                dg = np.abs(np.diag(lu[0]))
                if dg.min() > 1e-12 * dg.max():
                    S = sla.lu_solve(lu, rhs[sel], check_finite=False)
            except (sla.LinAlgError, ValueError):
                S = None
    if S is None:
        S = sla.lstsq(A, rhs, lapack_driver="gelsy", check_finite=False, cond=1e-10)[0]
    return Sensitivity(np.asarray(S))


def projected_residual(model, state, sens: Sensitivity, forces: np.ndarray, loads,
                       elastic_Q: np.ndarray, muscles=None) -> np.ndarray:
    """Sᵀ·(d − C_muscle·f) (k,) in N / N·m: the supplementary FDK reactions needed at
    ``state`` when the muscles pull with ``forces`` (N, in ``muscles`` order; None = the
    model's muscles) and the other reactions take what they can. At a posture whose recruitment
    gave ``forces`` this equals the recruited FDK reactions exactly (Sᵀ·C_reaction·λ = λ_fdk)."""
    from spinekit.core.dynamics import known_forces
    from spinekit.core.paths import path_set

    d = -known_forces(model, state, loads, elastic=elastic_Q)
    if forces is not None and len(forces):
        paths = path_set(model, muscles).evaluate(state.poses)
        d = d - paths.generalized_forces(forces)
    return sens.project(d)


# ----------------------------------------------------------------------------- Newton


#: a stiffness row and column below this (N/m, N·m/rad) and below rtol × the largest entry is
#: zero: the relative test alone called a 100 N/m disc shear "no stiffness" beside a 1e12 N/m
#: compression (the diagonal scaling below compares such measures fairly)
ZERO_STIFFNESS = 1e-6


def singular_measures(J: np.ndarray, names, rtol: float = 1e-9) -> list[str]:
    """Names of the FDK measures in the (near) null space of the k × k stiffness J (N/m,
    N·m/rad): first the measures with (near) zero rows and columns, else those that the null
    vectors of J, scaled to a unit diagonal, involve."""
    k = J.shape[0]
    if k == 0:
        return []
    scale = max(float(np.max(np.abs(J))), 1e-300)
    floor = min(rtol * scale, ZERO_STIFFNESS)
    zero = [names[i] for i in range(k)
            if np.max(np.abs(J[i]), initial=0.0) <= floor and np.max(np.abs(J[:, i]), initial=0.0) <= floor]
    if zero:
        return zero
    # scale rows and columns to unit diagonal-ish magnitude so translations and rotations compare
    d = np.sqrt(np.maximum(np.abs(np.diag(J)), 1e-300 * scale))
    Js = J / d[:, None] / d[None, :]
    try:  # singular values alone (3× faster) settle the common, clearly regular case; the
        # margin of 10 is far beyond the round-off between the two LAPACK paths, so near the
        # threshold the decision is taken exactly as before, by the full SVD below
        s = np.linalg.svd(Js, compute_uv=False)
        if s[-1] > 10.0 * rtol * s[0]:
            return []
    except np.linalg.LinAlgError:
        pass
    _, s, Vt = np.linalg.svd(Js)
    if s[-1] > rtol * s[0]:
        return []
    null = Vt[s <= rtol * s[0]]
    involved = np.max(np.abs(null), axis=0) > 0.1
    return [names[i] for i in np.flatnonzero(involved)]


def newton_step(J: np.ndarray, r: np.ndarray, measures: FDKMeasures, *, label: str = "",
                source: str = "<model>", what: str = "elastic") -> np.ndarray:
    """δm (k,; m or rad per measure) solving J·δm = −r, J (k × k; N/m, N·m/rad), r (k,; N or
    N·m: the FDK residual); raises F602 naming the measures on which J is singular (zero
    stiffness: nothing elastic — or, with a finite-difference Jacobian, nothing at all —
    responds to those measures, so no finite displacement balances their residual)."""
    bad = singular_measures(J, measures.names)
    if bad:
        raise SpinekitError(f602(measures, bad, label, source, what))
    try:
        lu = sla.lu_factor(J, check_finite=False)
        dm = sla.lu_solve(lu, -r, check_finite=False)
    except (sla.LinAlgError, ValueError):
        dm = None
    if dm is None or not np.all(np.isfinite(dm)):
        raise SpinekitError(f602(measures, list(measures.names), label, source, what))
    return dm


def limit_step(dm: np.ndarray, limits: np.ndarray) -> tuple[np.ndarray, float]:
    """``dm`` (k,) scaled down uniformly so that |dm_i| ≤ limits_i (m or rad per measure);
    returns (step, factor ≤ 1)."""
    ratio = float(np.max(np.abs(dm) / limits, initial=0.0))
    if ratio <= 1.0:
        return dm, 1.0
    return dm / ratio, 1.0 / ratio


# ----------------------------------------------------------------------------- diagnostics


def residual_text(measures: FDKMeasures, r: np.ndarray, tol: np.ndarray | None = None,
                  count: int = 5) -> str:
    """"L4L5.ty residual 12.3 N, …" for the ``count`` largest residuals relative to their
    tolerance (absolute values when ``tol`` is None)."""
    if measures.k == 0:
        return "none"
    score = np.abs(r) / (tol if tol is not None else 1.0)
    order = np.argsort(-score)[:count]
    parts = [f"{measures.names[i]} residual {r[i]:.3g} {measures.unit(i)}" for i in order]
    more = measures.k - len(order)
    over = int(np.sum(score > 1.0)) if tol is not None else measures.k
    tail = f" ({over} of {measures.k} above tolerance)" if tol is not None else ""
    return ", ".join(parts) + (" …" if more > 0 else "") + tail


def _line(measures: FDKMeasures, name: str) -> int:
    try:
        return measures.lines[measures.index(name)]
    except ValueError:
        return 0


#: elastic steps beyond which F601 adds the out-of-range hint (rad for rotations, m otherwise)
OUT_OF_RANGE = (0.5, 0.02)


def range_hint(measures: FDKMeasures, step) -> str:
    """'' or a hint when the elastic Newton step ``step`` (k,) that would balance the last
    residuals is out of any joint's range (> `OUT_OF_RANGE`): the recruited muscles then lean on
    the held FDK measures far more than the elasticity can take (docs/fdk.md §7)."""
    if step is None or not measures.k:
        return ""
    step = np.asarray(step, dtype=float)
    limit = np.where(measures.rotation, OUT_OF_RANGE[0], OUT_OF_RANGE[1])
    over = np.abs(step) / limit
    if not np.all(np.isfinite(step)) or over.max(initial=0.0) <= 1.0:
        return ""
    i = int(np.argmax(over))
    unit, value = ("rad", step[i]) if measures.rotation[i] else ("mm", 1000.0 * step[i])
    return (f"; balancing them by the elastic elements alone would move {measures.names[i]} by "
            f"{value:.3g} {unit}, far outside a joint's range: the recruited muscles lean on the held "
            f"FDK measures (docs/fdk.md §7)")


def nonconvergence(measures: FDKMeasures, r: np.ndarray, tol: np.ndarray, iterations: int,
                   label: str, source: str, severity: str = "error", reason: str = "",
                   step=None, hint: str = "") -> Diagnostic:
    """F601 "frame k (t = … s): FDK did not converge after N iterations; worst measures: …"
    (``iterations`` None: without "after N iterations"), with `range_hint` for the elastic step
    ``step`` (k,) when it is given, then ``hint`` (what to try)."""
    worst = measures.names[int(np.argmax(np.abs(r) / tol))] if measures.k else ""
    where = f"{label}: " if label else ""
    extra = f" ({reason})" if reason else ""
    after = f" after {iterations} iteration{'' if iterations == 1 else 's'}" if iterations is not None else ""
    return Diagnostic(source, _line(measures, worst), "F601",
                      f"{where}FDK did not converge{after}{extra}; worst "
                      f"measures: {residual_text(measures, r, tol)}{range_hint(measures, step)}{hint}", severity)


def f602(measures: FDKMeasures, names, label: str, source: str, what: str = "elastic",
         solver: str = "fdk") -> Diagnostic:
    """F602 for the matrix ``what`` of the solver ``solver``, singular on the measures ``names``;
    the hint names the option as ``--solver`` takes it."""
    where = f"{label}: " if label else ""
    kind = {"elastic": "elastic stiffness Sᵀ·K·S", "fd": "finite-difference Jacobian",
            "broyden": "secant (Broyden) Jacobian"}.get(what, what)
    if what == "fd":
        hint = ""
    elif solver == "fdk":
        hint = (" (or, if gravity or the muscles hold them, add the solver option jacobian=fd: "
                "--solver fdk:jacobian=fd)")
    else:  # fdk-concurrent solves with K_m⁻¹ whatever its jacobian option says
        hint = (" (or, if gravity or the muscles hold them, use the iterative solver with the option "
                f"jacobian=fd: --solver fdk:jacobian=fd; {solver} needs this stiffness whatever its options)")
    return Diagnostic(source, _line(measures, names[0]) if names else 0, "F602",
                      f"{where}singular FDK stiffness: the {kind} is singular on "
                      f"{', '.join(names)}; nothing responds to these measures, so no "
                      f"displacement can balance their residual — give them an elastic element "
                      f"with non-zero stiffness or drive them{hint}")
