"""Solver `fdk`: force-dependent kinematics by Newton iterations (Andersen et al. 2011).

Per frame (docs/fdk.md):

1. hold the FDK measures m at their current values with supplementary drivers; kinematics;
2. equilibrium assembly and recruitment (any criterion; the supplementary reactions are free
   columns like the joint reactions) — the supplementary reactions r(m) are the residuals;
3. if every |r_i| ≤ tol_i, stop; otherwise take a Newton step on r, limited to ``max_step`` /
   ``max_step_rotation`` and with backtracking; go to 1.

The Newton matrix (``jacobian``) is the elastic stiffness K_m = Sᵀ·K·S (S = dq/dm from the
kinematic Jacobian, K the exact elastic tangent stiffness) plus, with ``broyden`` (the default),
a secant estimate C of how the re-recruited muscles respond to the FDK measures (rank-one
updates after every recruitment, carried to the next frame); ``elastic`` uses K_m alone; ``fd``
a finite-difference Jacobian of the whole residual map (one recruitment per FDK measure). When
a step cannot reduce the residual the solver falls back on the elastic matrix and then — with at
most `fd_fallback_limit` FDK measures — on finite differences (`_fd_attempt`): the Jacobian is
split into the recruited muscles' response M = (J_L·S)ᵀ·∂f/∂m and the stiffness at fixed muscle
forces, the Newton step goes through the inner steps below with C = M, and Levenberg–Marquardt
on the whole Jacobian follows when that gives no decrease; the secant mode then resumes with the
fresh C. A finite-difference step is also offered when the secant iterations converge too slowly
to reach the tolerance within ``max_iterations`` (`_too_slow`), and a frame whose ‖r/tol‖
decreases by less than 1 % in each of 4 iterations stops as stalled (F601). docs/fdk.md §3, §7.

Between two recruitments the solver takes up to ``inner_iterations`` Newton steps with the
muscle forces held at their last recruited values (the residual at fixed muscle forces is
Sᵀ·(d − C_muscle·f), which needs kinematics and assembly but no convex solve, plus C·δm for the
muscles' expected response), so a recruitment is spent only to see how the muscles respond to
the new posture. ``inner_iterations=0`` is the plain method (one Newton step per recruitment).

The frame starts from the previous frame's FDK values, extrapolated linearly in time from the
two frames before when ``extrapolate`` is on, and from the neutral posture in the first frame
or after a frame that did not converge. A frame that does not converge is **restarted**
(`_restart`) from the neutral values with no carried secant response: with the elastic matrix
alone (no finite-difference offers on slow progress), then with the configured one (unless
that run was the frame's own, from neutral), then from the best run so far with the two
measures of every mirror pair (``*_l``/``*_r``) at their mean magnitude — that mirrored
start comes first, from the failed run, when its worst residual lies in the asymmetric mode of
a mirror pair (`_asymmetric`; ribcage, hold20_far: converged in 5 iterations instead of a
stalling elastic restart of 25 first); the first run that converges is taken, else the one
with the smallest max|r_i|/tol_i (the
recruitments of all runs are counted, ``extra["fdk_restarts"]`` says how many were made;
``iterations`` and ``fdk_history`` are the chosen run's). ``restart=false`` switches this off.
When the restarts do not converge either, a **partitioned search**
(`_partitioned`, ``partition=false`` switches it off) holds the worst measures along their elastic
Newton direction, converges the rest, and releases the frame where their reduced residual changes
sign (ribcage, lift20_round_back: rib 10 held at 0.4 rad; before: F601 at 136 × tol).
The start is not extrapolated across a jump (a measure that changed by more than one step
limit between the two frames before).
Frames that converge at once are not affected. On the ribcage model the iterations from
neutral reach the other branch of the activation pattern where the previous frame's branch
ends (flexion–extension motion, ≈ 44° with inertia: frames 10-20 converge so), and the
elastic restart converges on hold20_far.
One `Recruiter` per criterion is kept on the solver instance (reactions eliminated by default),
so the CVXPY problem is compiled once per model structure and re-solved in every iteration and
frame.

Reported per frame: ``iterations`` (residual evaluations at accepted iterates, the first one
included), ``residual`` (max |r_i| over the FDK measures, N or N·m), ``displacements``
("joint.measure" → m or rad); ``extra`` carries ``fdk_residuals`` and ``fdk_tolerances`` (per
measure), ``fdk_history`` (max |r_i|/tol_i per iterate), ``fdk_recruitments`` (convex solves,
backtracking and finite differences included), ``fdk_inner_steps`` besides ``state``,
``elastic``, ``equilibrium``. A frame that does not converge raises F601 (or, with
``on_nonconvergence=warn``, returns converged=False with F601 as a warning); a singular stiffness
raises F602 naming the measures. ``time_limit`` (s per frame, 0: none) ends a frame whose
iterations, restarts and search take longer: F601 with the best iterate seen (kept as the
frame's result with ``on_nonconvergence=warn``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from spinekit.core.errors import SpinekitError
from spinekit.core.fdk import (FDK_SETTINGS, MIN_TOLERANCE, FDKMeasures, FDKSettings, fdk_measures, limit_step,
                               neutral_fdk_values, newton_step, nonconvergence, projected_residual, resolve_settings,
                               sensitivity, singular_measures, f602)
from spinekit.core.protocols import FrameSolution, parse_float
from spinekit.plugins.solvers.rigid import RigidSolver


def _held_settings(cfg: FDKSettings, held: np.ndarray, max_iterations: int) -> FDKSettings:
    """Settings of a reduced solve of the partitioned search: the measures ``held`` (k,) bool
    keep their start values and have an infinite tolerance; elastic Newton matrix."""
    return dataclasses.replace(cfg, hold=held, tolerance=np.where(held, np.inf, cfg.tolerance),
                               jacobian="elastic", max_iterations=min(cfg.max_iterations, max_iterations))


def _held_step(cfg, J, r, meas, **kw) -> np.ndarray:
    """`newton_step` J·δm = −r, with δm_i = 0 on the measures ``cfg`` holds (if any)."""
    if cfg.hold is not None:
        idx = np.flatnonzero(cfg.hold)
        J, r = J.copy(), r.copy()
        J[idx, :] = 0.0
        J[idx, idx] = 1.0
        r[idx] = 0.0
    return newton_step(J, r, meas, **kw)


def _partner(names):
    """i → the index of the mirror partner of measure i ("CV_7_l.rz" ↔ "CV_7_r.rz"), or None."""
    pos = {nm: i for i, nm in enumerate(names)}

    def partner(i):
        joint, _, q = names[i].rpartition(".")
        side = {"_l": "_r", "_r": "_l"}.get(joint[-2:])
        return pos.get(f"{joint[:-2]}{side}.{q}") if side else None
    return partner


@dataclass
class Evaluation:
    """One residual evaluation: FDK values ``m`` (k,), kinematic ``state``, ``eq``uilibrium,
    ``el``astic forces, ``rec``ruitment, residuals ``r`` (k,) N / N·m, contact columns ``cc``."""

    m: np.ndarray
    state: Any
    eq: Any
    el: Any
    rec: Any
    r: np.ndarray
    cc: Any = None
    diags: tuple = ()
    k_reactions: int = 0
    sens: Any = field(default=None, repr=False)
    Jel: Any = field(default=None, repr=False)
    Km: Any = field(default=None, repr=False)

    def score(self, tol: np.ndarray) -> float:
        """Largest |residual| / tolerance (≤ 1: converged); ``tol`` (k,) N / N·m."""
        return float(np.max(np.abs(self.r) / tol, initial=0.0))

    def merit(self, tol: np.ndarray) -> float:
        """Σ (residual / tolerance)², the line search's merit (dimensionless)."""
        return float(np.sum((self.r / tol) ** 2))


def _now() -> float:
    """The clock of `time_limit` (s; a function of its own so that tests can replace it)."""
    return time.monotonic()


class _TimeUp(Exception):
    """A frame's ``time_limit`` has passed (raised by `FDKSolver.evaluate`; not a SpinekitError,
    which the iterations catch on their way)."""


@dataclass
class _Clock:
    """A frame's time limit: the ``deadline`` (time.monotonic() s; inf: none) and the best
    evaluation seen by the tolerances ``tol`` (max|r_i|/tol_i), with the count of evaluations."""

    deadline: float = math.inf
    tol: Any = None
    best: Any = None
    evaluations: int = 0

    def check(self) -> None:
        if _now() > self.deadline:
            raise _TimeUp()

    def seen(self, ev):
        self.evaluations += 1
        if self.tol is not None and (self.best is None or ev.score(self.tol) < self.best.score(self.tol)):
            self.best = ev
        return ev


@dataclass
class _Run:
    """One run of the frame's iterations: the last ``ev``aluation, whether it converged,
    ``its`` (accepted iterates), ``inner`` steps, ``history``, diagnostics, the stop ``reason``,
    the secant response ``C``, ``recruitments`` and the start values ``m0``."""

    ev: Evaluation
    converged: bool
    its: int
    inner: int
    history: list
    diags: list
    reason: str
    C: np.ndarray
    recruitments: int
    m0: np.ndarray
    restarts: int = 0
    partition: dict | None = None


class FDKSolver(RigidSolver):
    """Iterative FDK: Newton on the supplementary reactions of the FDK measures."""

    name: ClassVar[str] = "fdk"
    description: ClassVar[str] = ("force-dependent kinematics (Andersen et al. 2011): Newton steps on "
                                  "the FDK residuals with the elastic stiffness")
    option_types: ClassVar[dict] = {"tolerance": parse_float}
    settings_keys: ClassVar[frozenset[str]] = RigidSolver.settings_keys | FDK_SETTINGS

    def __init__(self, tolerance: float | None = None, max_iterations: int = 40, max_step: float = 0.005,
                 max_step_rotation: float = 0.1, line_search: bool = True, on_nonconvergence: str = "error",
                 jacobian: str = "broyden", inner_iterations: int = 10, extrapolate: bool = True,
                 contacts: bool = False, eliminate_reactions: bool = True, reserves: bool = False,
                 stiffness_scale: float = 1.0, cvxpy_solver: str = "", restart: bool = True,
                 partition: bool = True, time_limit: float = 0.0):
        super().__init__(eliminate_reactions=eliminate_reactions, reserves=reserves,
                         stiffness_scale=stiffness_scale, cvxpy_solver=cvxpy_solver)
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.max_step = max_step
        self.max_step_rotation = max_step_rotation
        self.line_search = line_search
        self.on_nonconvergence = on_nonconvergence
        self.jacobian = jacobian
        self.inner_iterations = inner_iterations
        self.extrapolate = extrapolate
        self.contacts = contacts
        self.restart = restart
        self.partition = partition
        self.time_limit = time_limit

    def __getstate__(self) -> dict:
        """Pickling (e.g. for remote executors) keeps the options and the Recruiters (which drop
        their compiled problems themselves) and the reaction index (keyed by names), and drops a
        frame's clock; per-model structures live in `spinekit.core.cache`, not on the solver."""
        return {k: v for k, v in self.__dict__.items() if k != "_clock"}

    def validate(self, source: str = "<plugins>") -> None:
        from spinekit.core.fdk import JACOBIANS
        from spinekit.core.protocols import OptionProblems

        label = f"solver '{self.name}'"
        problems = OptionProblems(source)
        problems.attempt(super().validate, source)  # stiffness_scale
        problems.check(self.on_nonconvergence in ("error", "warn"), f"{label}: on_nonconvergence must be 'error' or "
                                                                    f"'warn', got '{self.on_nonconvergence}'")
        problems.check(self.jacobian in JACOBIANS,
                       f"{label}: jacobian must be one of {', '.join(JACOBIANS)}, got '{self.jacobian}'")
        for key in ("max_step", "max_step_rotation"):
            v = getattr(self, key)
            problems.check(isinstance(v, (int, float)) and np.isfinite(v) and v > 0,
                           f"{label}: {key} must be a positive number, got {v!r}")
        problems.check(self.tolerance is None or (np.isfinite(self.tolerance) and self.tolerance >= MIN_TOLERANCE),
                       f"{label}: tolerance must be a number ≥ {MIN_TOLERANCE:g} (N or N·m: the accuracy of a "
                       f"recruitment), got {self.tolerance!r}")
        problems.check(isinstance(self.time_limit, (int, float)) and np.isfinite(self.time_limit)
                       and self.time_limit >= 0,
                       f"{label}: time_limit must be a number of seconds ≥ 0 (0: no limit), got {self.time_limit!r}")
        problems.check(int(self.max_iterations) >= 1, f"{label}: max_iterations must be ≥ 1, got {self.max_iterations!r}")
        problems.check(int(self.inner_iterations) >= 0,
                       f"{label}: inner_iterations must be ≥ 0, got {self.inner_iterations!r}")
        problems.raise_if_any()

    # -- pieces --------------------------------------------------------------------------

    #: accepted equilibrium residual of a recruitment inside the FDK iterations,
    #: ``atol + rtol·scale`` (N or N·m): far below any FDK tolerance, but above the
    #: round-off that large models (the ribcage) leave after refinement (≈ 1e-5 N)
    recruitment_tolerance: ClassVar[tuple[float, float]] = (1e-4, 1e-8)

    def recruiter_options(self) -> dict:
        """The Recruiter's equilibrium tolerance inside the FDK iterations (`recruitment_tolerance`)."""
        atol, rtol = self.recruitment_tolerance
        return {"atol": atol, "rtol": rtol}

    def settings(self, model, frame) -> tuple[FDKMeasures, FDKSettings]:
        meas = fdk_measures(model)
        cfg = resolve_settings(meas, self.get_params(), frame.settings, model.source or model.name)
        return meas, cfg

    def start_values(self, model, frame, meas: FDKMeasures) -> np.ndarray:
        """FDK values to start the frame from (see the module docstring)."""
        m = self._neutral(model, meas)
        prev = frame.previous
        disp = getattr(prev, "displacements", None) or {}
        if prev is None or not all(nm in disp for nm in meas.names):
            return m
        m = np.array([disp[nm] for nm in meas.names], dtype=float)
        older = getattr(prev, "extra", {}).get("fdk_previous")
        t1 = getattr(prev, "extra", {}).get("fdk_time")
        if self.extrapolate and older is not None and t1 is not None and getattr(prev, "converged", False):
            t0, m0 = older
            m0 = np.asarray(m0, float)
            # no extrapolation across a jump (a change of a measure beyond one step limit: the
            # previous frame went over to another equilibrium, e.g. after a restart)
            limits = self.settings(model, frame)[1].step_limits(meas)
            if len(m0) == len(m) and t1 > t0 and np.all(np.abs(m - m0) <= limits):
                m = m + (frame.time - t1) / (t1 - t0) * (m - m0)
        return m

    def _kinematics(self, model, frame, meas, m, start, velocities=True):
        from spinekit.core.kinematics import solve_frame

        values = dict(zip(meas.names, map(float, m)))
        return solve_frame(model, frame.time, frame.variables, fdk_values=values, start=start,
                           velocities=velocities)

    def _reaction_index(self, eq, meas) -> np.ndarray:
        key = eq.reaction_names
        cache = self.__dict__.setdefault("_rindex", {})
        if key not in cache:
            pos = {nm: i for i, nm in enumerate(key)}
            cache[key] = np.array([pos[nm] for nm in meas.names], dtype=int)
        return cache[key]

    def _recruit(self, model, eq, state, frame, criterion):
        """(RecruitmentResult, ContactColumns or None, diagnostics)."""
        if self.contacts and model.contacts:
            from spinekit.core.contacts import recruit_with_contacts

            return recruit_with_contacts(self, model, eq, state, frame, criterion)
        return self.recruit(eq, frame, criterion), None, ()

    def try_evaluate(self, model, frame, criterion, meas, m, start, cfg) -> Evaluation | None:
        """`evaluate`, or None where kinematics or the muscles cannot reach ``m`` (K303, K304,
        R501) and the step may be shortened (``cfg.line_search``); other errors are raised."""
        try:
            return self.evaluate(model, frame, criterion, meas, m, start)
        except SpinekitError as exc:
            if not cfg.line_search or not {d.code for d in exc.diagnostics} <= {"K303", "K304", "R501"}:
                raise
            return None

    def evaluate(self, model, frame, criterion, meas, m, start) -> Evaluation:
        """One residual evaluation at FDK values ``m`` (`_evaluate`), within the frame's
        ``time_limit`` (checked before, the evaluation recorded after for the best iterate)."""
        clock = self.__dict__.get("_clock") or _Clock()
        clock.check()
        return clock.seen(self._evaluate(model, frame, criterion, meas, m, start))

    def _evaluate(self, model, frame, criterion, meas, m, start) -> Evaluation:
        """Kinematics, assembly and recruitment at FDK values ``m`` (what a subclass replaces,
        e.g. `fdk-concurrent`)."""
        state = self._kinematics(model, frame, meas, m, start)
        eq, el = self.equilibrium(model, frame, state)
        rec, cc, diags = self._recruit(model, eq, state, frame, criterion)
        idx = self._reaction_index(eq, meas)
        r = np.asarray(rec.reactions[idx], dtype=float)
        return Evaluation(np.asarray(m, float).copy(), state, eq, el, rec, r, cc, tuple(diags),
                          eq.C_reaction.shape[1])

    def _fixed_forces(self, model, ev: Evaluation):
        """Callable poses → body forces (6n,) of what the recruitment chose besides muscles and
        joint reactions (contact forces, reserves), held at their values."""
        rec = ev.rec
        prob = rec.problem
        fixed = np.zeros(prob.m)
        if prob.n_reserves:
            fixed = fixed + prob.reserve_matrix @ (rec.reserves / prob.reserve_strength)
        if ev.cc is not None and len(ev.cc.names):
            from spinekit.core.contacts import contact_set

            cs = contact_set(model)
            lam = np.asarray(rec.reactions[ev.k_reactions:ev.k_reactions + len(ev.cc.names)], float)
            active = ev.cc.active.copy()
            return lambda poses: fixed + cs.generalized_forces(poses, np.where(active, lam, 0.0))
        return lambda poses: fixed

    def _fixed_residual(self, model, frame, meas, ev: Evaluation, m, start, fixed):
        """(residual at fixed muscle forces, state, elastic forces, sensitivity) at FDK values m."""
        from spinekit.core.elastic import elastic_forces

        st = self._kinematics(model, frame, meas, m, start, velocities=False)
        st = dataclasses.replace(st, velocity=ev.state.velocity, acceleration=ev.state.acceleration)
        el = elastic_forces(model, st, scale=frame.settings.get("stiffness_scale", self.stiffness_scale))
        sens = sensitivity(model, st, meas)
        loads = frame.loads(st.poses)
        g = projected_residual(model, st, sens, ev.rec.forces, loads, el.Q)
        g = g - sens.project(fixed(st.poses))
        return g, st, el, sens

    def _jacobian(self, model, frame, criterion, meas, cfg, ev: Evaluation, mode: str,
                  forces: bool = False, h_scale=None):
        """Sᵀ·K·S ("elastic", cached on ``ev``) or the finite-difference Jacobian of the whole
        residual map ("fd": one recruitment per FDK measure, forward or backward)."""
        if ev.sens is None:
            ev.sens = sensitivity(model, ev.state, meas)
        if getattr(ev, "Jel", None) is None:
            ev.Jel = ev.sens.reduced(ev.el.K)
        if mode != "fd":
            return ev.Jel
        # finite differences of the whole residual map (muscles re-recruited)
        limits = cfg.step_limits(meas)
        h = np.maximum(self.fd_relative_step * limits, np.where(meas.rotation, 1e-6, 1e-7))
        if h_scale is not None:  # differences over the scale of the last steps (a secant)
            h = np.minimum(np.maximum(h, np.abs(h_scale)), limits)
        J = np.zeros((meas.k, meas.k))
        dF = np.zeros((len(ev.rec.forces), meas.k))
        Jel = ev.Jel
        for i in range(meas.k):
            J[:, i] = Jel[:, i]  # kept if neither side can be recruited
            for sign in (1.0, -1.0):
                mi = ev.m.copy()
                mi[i] += sign * h[i]
                try:
                    evi = self.evaluate(model, frame, criterion, meas, mi, ev.state)
                except SpinekitError:
                    continue
                J[:, i] = (evi.r - ev.r) / (sign * h[i])
                dF[:, i] = (evi.rec.forces - ev.rec.forces) / (sign * h[i])
                break
        return (J, dF) if forces else J

    def _inner(self, model, frame, meas, cfg, ev: Evaluation, J: np.ndarray, C: np.ndarray,
               dm: np.ndarray):
        """Newton steps from ``ev`` with the muscle forces held at their recruited values.

        The residual predicted for the next recruitment is ĝ(m) = g(m) + C·(m − m₀): g the
        residual at fixed muscle forces (`_fixed_residual`), C the estimated response of the
        recruited muscles (k × k, secant-updated between recruitments; zero for
        ``jacobian=elastic``). Steps use the Jacobian J (Sᵀ·K·S) + C, Broyden-updated on g.
        Returns (FDK values to recruit at next, start state, g there or None, steps taken)."""
        tol = cfg.tolerance
        limits = cfg.step_limits(meas)
        fixed = self._fixed_forces(model, ev)
        m0 = ev.m
        m, g, start = ev.m.copy(), ev.r.copy(), ev.state
        phi = float(np.sum((g / tol) ** 2))
        B = J.copy()
        steps = 0
        source = model.source or model.name
        for j in range(cfg.inner_iterations):
            step, _ = limit_step(dm, limits)
            alpha, accepted = 1.0, False
            for _ in range(6 if cfg.line_search else 1):
                trial = m + alpha * step
                try:
                    g2, st2, el2, sens2 = self._fixed_residual(model, frame, meas, ev, trial, start, fixed)
                except SpinekitError:
                    alpha *= 0.5
                    continue
                gh2 = g2 + C @ (trial - m0)
                phi2 = float(np.sum((gh2 / tol) ** 2))
                if not cfg.line_search or phi2 < phi:
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                if steps == 0:  # nothing better along this direction: recruit at the full step
                    return m + step, start, None, steps
                break
            steps += 1
            sv = trial - m
            y = g2 - g
            ss = float(sv @ sv)
            if ss > 0:
                B = B + np.outer(y - B @ sv, sv) / ss
            m, g, start, phi = trial, g2, st2, phi2
            gh = g + C @ (m - m0)
            if np.max(np.abs(gh) / tol) <= 0.1 or j + 1 == cfg.inner_iterations:
                break
            try:
                dm = _held_step(cfg, B + C, gh, meas, label=frame.label, source=source)
            except SpinekitError:
                B = sens2.reduced(el2.K)
                dm = _held_step(cfg, B + C, gh, meas, label=frame.label, source=source)
        return m, start, (g if steps else None), steps

    # -- the frame -----------------------------------------------------------------------

    def first_evaluation(self, model, frame, criterion, meas, prev_state):
        """(start values, evaluation): at the warm-start values, or, when those fail, at the
        plain start (the evaluation then holds the plain start; the start values returned stay
        the warm ones, as the iteration's bookkeeping expects)."""
        m = self.start_values(model, frame, meas)
        try:
            return m, self.evaluate(model, frame, criterion, meas, m, prev_state)
        except SpinekitError:
            m_plain = self._plain_start(model, frame, meas)
            if m_plain is None or np.array_equal(m_plain, m):
                raise
            return m, self.evaluate(model, frame, criterion, meas, m_plain, prev_state)

    def solve_frame(self, model, frame, criterion) -> FrameSolution:
        """The frame within ``time_limit`` (`_solve_frame`); at the limit, F601 with the best
        iterate seen (`_timed_out`)."""
        meas, cfg = self.settings(model, frame)
        limit = float(self.time_limit or 0.0)
        self._clock = _Clock(_now() + limit if limit > 0 else math.inf, cfg.tolerance)
        try:
            return self._solve_frame(model, frame, criterion)
        except _TimeUp:
            return self._timed_out(model, frame, meas, cfg, self._clock)
        finally:
            self._clock = None

    def _timed_out(self, model, frame, meas, cfg, clock: _Clock) -> FrameSolution:
        """The frame's result when its time limit passed: F601 naming the limit, with the best
        evaluation seen (raised, or kept with ``on_nonconvergence=warn``)."""
        ev = clock.best
        if ev is None:
            from spinekit.core.errors import Diagnostic

            where = f"{frame.label}: " if frame.label else ""
            raise SpinekitError(Diagnostic(model.source or model.name, 0, "F601",
                                           f"{where}the time limit of {self.time_limit:g} s (solver option "
                                           "time_limit) passed before the first evaluation: nothing to report, "
                                           "even with on_nonconvergence=warn"))
        n = clock.evaluations
        reason = (f"the time limit of {self.time_limit:g} s, solver option time_limit, passed after "
                  f"{n} evaluation{'s' if n != 1 else ''}; residuals of the best evaluation seen")
        diags = list(ev.state.warnings) + list(ev.rec.diagnostics) + list(ev.diags)
        self._not_converged(model, frame, meas, cfg, ev, None, reason, diags)
        sol = self._solution(model, frame, meas, cfg, ev, False, 1, 0, [ev.score(cfg.tolerance)], diags)
        sol.extra["fdk_recruitments"] = clock.evaluations
        return sol

    def _solve_frame(self, model, frame, criterion) -> FrameSolution:
        meas, cfg = self.settings(model, frame)
        prev = frame.previous
        prev_state = prev.extra.get("state") if prev is not None else None
        restart = self.restart and meas.k > 0
        # after a frame that did not converge, its values and secant response hold the stalled
        # iterate: the frame starts with the restarts from neutral
        after_failure = prev is not None and not getattr(prev, "converged", True)
        run = None if restart and after_failure else \
            self._iterate(model, frame, criterion, meas, cfg, prev_state,
                          self._carried_response(cfg, prev, meas.k))
        if restart and (run is None or not run.converged):
            run = self._restart(model, frame, criterion, meas, cfg, prev_state, run) or run
        if restart and self.partition and run is not None and not run.converged and run.reason \
                and meas.k > 1:  # stalled or no descent (a kinked minimum), not out of iterations
            run = self._partitioned(model, frame, criterion, meas, cfg, prev_state, run)
        if run is None:  # no restart could be evaluated
            run = self._iterate(model, frame, criterion, meas, cfg, prev_state,
                                self._carried_response(cfg, prev, meas.k))
        ev = run.ev
        if not run.converged:
            # the Newton iterations of its last run (its = the iterates, the start included)
            self._not_converged(model, frame, meas, cfg, ev, run.its - 1, run.reason, run.diags)
        sol = self._solution(model, frame, meas, cfg, ev, run.converged, run.its, run.inner,
                             run.history, run.diags)
        sol.extra["fdk_recruitments"] = run.recruitments
        if run.restarts:
            sol.extra["fdk_restarts"] = run.restarts
        if run.partition:
            sol.extra["fdk_partition"] = run.partition
        if cfg.jacobian == "broyden":
            sol.extra["fdk_response"] = run.C
        return sol

    @staticmethod
    def _neutral(model, meas) -> np.ndarray:
        neutral = neutral_fdk_values(model)
        return np.array([neutral[tuple(nm.rsplit(".", 1))] for nm in meas.names], dtype=float)

    def _restart(self, model, frame, criterion, meas, cfg, prev_state, run):
        """Restarts of a frame that did not converge (``run``; None: not tried, the previous
        frame did not converge), each from the neutral FDK values with no carried secant
        response, until one converges: with the elastic matrix Sᵀ·K·S alone
        (``jacobian=elastic``, with its usual finite-difference fallback), then with the
        configured matrix (unless ``run`` already started from neutral with it). The iterations
        from neutral can reach an equilibrium on another branch of the muscles' activation
        pattern than the previous frame's, where that branch ends (ribcage model, flexion 44°
        with inertia: rib 10 rotated 0.01 rad on the branch of 40°, 0.4 rad on the one that
        continues); the elastic directions, not bent by a secant estimate of the muscles'
        response, lead there most reliably (measured: frames 10, 11, 15, 18, 20 of the
        flexion–extension motion, against 11, 15, 18 with the secant matrix). The elastic
        restart offers no finite-difference steps on slow progress: they move the iterate, and
        on the ribcage model holding 20 kg far out they threw it back (stall at 4 × tol;
        without them: converged in 30 iterations). The last restart starts from the best run
        so far with its mirror pairs equalised (`_mirrored`), with the configured matrix: in a
        left–right symmetric task the iterations can stall in an asymmetric kinked minimum
        (ribcage, hold20_far: CV_7_l/r.rz residuals −0.0074/−0.0046 N·m, of equal sign, at
        1.47 × tol after both restarts); from the equalised values it converges in 2
        iterations. When the worst residual of ``run`` lies in the asymmetric mode of its
        mirror pair (`_asymmetric`: the drift that equalising removes), the mirrored start from
        ``run`` comes first, and the restarts from neutral follow only if it does not converge
        (hold20_far: the first run ends at 4.07 × tol, rib 7 residuals +0.0203/+0.0180 N·m at
        ±0.19 rad; mirrored, it converges in 5 iterations, ≈ 6 s, where the elastic restart
        took ≈ 25 s to stall); in the symmetric mode (lift20_round_back, lift20_bent_knees) the
        order is unchanged. Returns the converged run, else the one with the smallest
        max|r_i|/tol_i (None when ``run`` is None and no restart could be evaluated);
        recruitments of all runs are counted."""
        m_neutral = self._neutral(model, meas)
        tol = cfg.tolerance
        tries = []  # (settings, finite-difference offers on slow progress)
        if cfg.jacobian != "elastic":
            tries.append((dataclasses.replace(cfg, jacobian="elastic"), False))
        if run is None or not np.array_equal(run.m0, m_neutral):
            tries.append((cfg, True))
        best = run
        total = run.recruitments if run is not None else 0
        restarts = 0

        def attempt(c, m0, offers) -> bool:
            """One restart from ``m0``; True when it converged."""
            nonlocal best, total, restarts
            again = self._fresh(model, frame, criterion, meas, c, prev_state, m0, offers)
            if again is None:  # this restart cannot be evaluated (e.g. at neutral): the next
                return False
            total += again.recruitments
            restarts += 1
            if best is None or again.converged or again.ev.score(tol) < best.ev.score(tol):
                best = again
            return again.converged

        mirrored = []  # the runs whose mirror-equalised values were a start already

        def mirror(source) -> bool:
            """A restart from ``source``'s values with their mirror pairs equalised."""
            mirrored.append(source)
            m_mirror = self._mirrored(meas.names, source.ev.m)
            return m_mirror is not None and attempt(cfg, m_mirror, True)

        # first the mirrored start when the failed run is off in the asymmetric mode of a pair
        # (a drift that equalising the pair removes); then the restarts from neutral; last the
        # mirrored start from the best run, unless that run was mirrored already
        done = run is not None and self._asymmetric(meas.names, run.ev, tol) and mirror(run)
        if not done and not any(attempt(c, m_neutral, offers) for c, offers in tries) \
                and best is not None and not any(best is r for r in mirrored):
            mirror(best)
        if best is not None:
            best.recruitments, best.restarts = total, restarts
        return best

    def _fresh(self, model, frame, criterion, meas, cfg, prev_state, m0, offers):
        """A run of the frame from ``m0`` as a fresh solve: no carried secant response and the
        recruitments' warm starts forgotten (the fast path's start would be the stalled
        iterate; a structure's fallback to its criterion's slack is kept: the restarts and
        the partitioned search solve the map the run has been solving, not the exact answers
        again until the next switch); None when it cannot be evaluated (SpinekitError, e.g.
        kinematics at m0)."""
        self.reset_warm_starts(keep_fallbacks=True)
        try:
            return self._iterate(model, frame, criterion, meas, cfg, prev_state,
                                 np.zeros((meas.k, meas.k)), m0=m0, offers=offers)
        except SpinekitError:
            return None

    @staticmethod
    def _asymmetric(names, ev: Evaluation, tol: np.ndarray) -> bool:
        """Whether the worst residual of ``ev`` (max |r_i|/tol_i) lies mostly in the asymmetric
        mode of its mirror pair (`_partner`): with σ = sign(m_i)·sign(m_j) the sign that maps
        one measure of the pair onto its mirror image (as `_mirrored` keeps it), a left–right
        symmetric state has r_j = σ·r_i, so r_i + σ·r_j is the symmetric and r_i − σ·r_j the
        asymmetric part. False without a partner or with a measure at zero (no sign)."""
        if not len(ev.r):
            return False
        i = int(np.argmax(np.abs(ev.r) / tol))
        j = _partner(names)(i)
        if j is None:
            return False
        sigma = np.sign(ev.m[i]) * np.sign(ev.m[j])
        return bool(sigma != 0 and abs(ev.r[i] - sigma * ev.r[j]) > abs(ev.r[i] + sigma * ev.r[j]))

    @staticmethod
    def _mirrored(names, m) -> np.ndarray | None:
        """``m`` with the two measures of every mirror pair (`_partner`: "CV_7_l.rz",
        "CV_7_r.rz") at the mean of their magnitudes, each keeping its sign; None when that
        changes nothing (no pairs, or already equal). A start value only: where a pair's
        mirror images have equal signs it is symmetric, otherwise the iterations fix it."""
        out, partner = m.copy(), _partner(names)
        for i in range(len(m)):
            j = partner(i)
            if j is not None and i < j:
                a = 0.5 * (abs(m[i]) + abs(m[j]))
                out[i], out[j] = np.copysign(a, m[i]), np.copysign(a, m[j])
        return None if np.array_equal(out, m) else out

    #: partitioned search (`_partitioned`): the measures held are those within this share of
    #: the worst max|r_i|/tol_i (at most `partition_size`); they are scanned at these multiples
    #: of their elastic Newton step, then at ×`partition_growth` each up to `partition_reach`
    #: step limits, brackets narrowed by false position up to `partition_refinements` times; a
    #: reduced solve has at most `partition_iterations`
    partition_share: ClassVar[float] = 0.8
    partition_size: ClassVar[int] = 4
    partition_scan: ClassVar[tuple] = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
    partition_reach: ClassVar[float] = 6.0
    partition_growth: ClassVar[float] = 1.25
    partition_refinements: ClassVar[int] = 6
    partition_iterations: ClassVar[int] = 20
    #: the search stops scanning once it has spent this multiple of the recruitments of the
    #: runs before it (a cost cap: reduced solves that do not converge fall back on finite
    #: differences; lift20_round_back needs 2.3×)
    partition_budget: ClassVar[float] = 3.0

    def _partitioned(self, model, frame, criterion, meas, cfg, prev_state, run):
        """Partitioned search after the restarts failed (``partition``, with ``restart``; only
        when the best run stalled or found no descent, not when it ran out of iterations): a
        frame stuck on a few measures whose residual has a kinked minimum (an activation ridge,
        docs/fdk.md §7) is split. The worst measures H (`partition_share`, `partition_size`)
        are held at m_H(s) = m_H + s·d, d = −(K_HH)⁻¹·r_H the elastic Newton step of the held
        block at the best run, and the other measures are converged with H held (elastic
        iterations); s runs over `partition_scan` and on by `partition_growth` (|s·d| within
        `partition_reach` step limits: d is only a direction, the true reduced stiffness can be
        far from K_HH), each reduced solve starting from the last one that converged. Where the
        projected reduced residual dᵀ·(r_H/tol_H) changes sign between two scanned values the
        bracket is narrowed by false position (Illinois); a reduced solution (scanned or from
        the bracket) whose held residuals are within tolerance too is the result, else the frame
        is released (all measures free) from the bracket end with the smaller residual. On the
        ribcage model lifting 20 kg bent over (lift20_round_back) the iterations stall with rib
        10 at ≈ 0.005 rad (136 × tol); held at 0.40 rad with the rest converged, its reduced
        residual changes sign and the released frame converges (on the branch of flexion60). Lifting
        with bent knees (in_vivo/lift20_bent_knees) they stall with rib 8 at ∓0.0075 rad
        (3.1 × tol, d = 0.0035 rad): the reduced residual is +0.027 N·m there, +0.51 at 0.035,
        and changes sign at 0.074 rad (s ≈ 19), where the reduced solution meets every
        tolerance. Returns the converged run, else ``run``; recruitments of all solves are
        counted."""
        tol = cfg.tolerance
        ev = run.ev
        score = np.abs(ev.r) / tol
        worst = np.argsort(-score)[:self.partition_size]
        held = np.zeros(meas.k, bool)
        held[worst[score[worst] >= self.partition_share * score[worst[0]]]] = True
        limits = cfg.step_limits(meas)
        Jel = self._jacobian(model, frame, criterion, meas, cfg, ev, "elastic")
        try:
            d = -np.linalg.solve(Jel[np.ix_(held, held)], ev.r[held])
        except np.linalg.LinAlgError:
            return run
        if not np.all(np.isfinite(d)) or not np.any(d):
            return run
        reach = self.partition_reach / np.max(np.abs(d) / limits[held])  # largest s
        sub = _held_settings(cfg, held, self.partition_iterations)
        total = [run.recruitments]
        budget = run.recruitments * (1.0 + self.partition_budget)

        def solve(c, m):
            r = self._fresh(model, frame, criterion, meas, c, prev_state, m, offers=c is cfg)
            if r is not None:
                total[0] += r.recruitments
            return r

        def reduced(s, m):
            if total[0] > budget:
                return None
            m = m.copy()
            m[held] = ev.m[held] + s * d
            r = solve(sub, m)
            return (s, r, float(d @ (r.ev.r[held] / tol[held]))) if r is not None and r.converged else None

        info = {"held": [meas.names[i] for i in np.flatnonzero(held)]}

        def result(s, r, reduced=False):
            """``r`` as the search's result at ``s``; ``reduced``: a reduced solve whose held
            residuals are within tolerance as well, an equilibrium of the whole frame (its
            history gains the score with every measure's tolerance)."""
            info["s"] = s
            if reduced:
                r.converged, r.history = True, [*r.history, float(r.ev.score(tol))]
            r.recruitments, r.restarts, r.partition = total[0], run.restarts, info
            return r

        scan = list(self.partition_scan)
        while self.partition_growth * scan[-1] <= reach:  # small d: on to the reach in step limits
            scan.append(self.partition_growth * scan[-1])
        last = None
        for s in scan:
            if s > reach or total[0] > budget:
                break
            cur = reduced(s, last[1].ev.m if last else ev.m)
            if cur is None:
                continue
            if cur[1].ev.score(tol) <= 1.0:  # a scanned point already within every tolerance
                return result(*cur[:2], reduced=True)
            if last is not None and np.sign(cur[2]) != np.sign(last[2]):
                lo, hi = last, cur
                fl, fh, kept = lo[2], hi[2], None
                for _ in range(self.partition_refinements):
                    mid = reduced((lo[0] * fh - hi[0] * fl) / (fh - fl), lo[1].ev.m)
                    if mid is None:
                        break
                    if mid[1].ev.score(tol) <= 1.0:  # held residuals within tolerance as well
                        return result(*mid[:2], reduced=True)
                    # false position; Illinois: an end kept a second time in a row counts half
                    if np.sign(mid[2]) == np.sign(lo[2]):
                        lo, fl = mid, mid[2]
                        fh, kept = (0.5 * fh if kept == "hi" else fh), "hi"
                    else:
                        hi, fh = mid, mid[2]
                        fl, kept = (0.5 * fl if kept == "lo" else fl), "lo"
                for end in sorted((lo, hi), key=lambda e: abs(e[2])):
                    full = solve(cfg, end[1].ev.m)
                    if full is not None and full.converged:
                        return result(end[0], full)
            last = cur
        run.recruitments, run.partition = total[0], {**info, "s": None}  # searched, no release converged
        return run

    def _iterate(self, model, frame, criterion, meas, cfg, prev_state, C, m0=None, offers=True):
        """The Newton iterations of one frame from the warm start (`first_evaluation`) or, with
        ``m0``, from those FDK values; ``offers=False``: no finite-difference step offered on
        slow progress (`_too_slow`; the fallback on a failed step stays). Returns an `_Run`
        (converged or not; nothing raised for non-convergence)."""
        if m0 is None:
            m, ev = self.first_evaluation(model, frame, criterion, meas, prev_state)
        else:
            m, ev = m0, self.evaluate(model, frame, criterion, meas, m0, prev_state)
        its = 1
        tol = cfg.tolerance
        history = [ev.score(tol)]
        reason = ""
        state = {"its": its, "inner": 0, "fd": 0}
        # directions, in order: the configured Jacobian; when its step fails, the plain elastic
        # one (secant correction dropped) and, for few FDK measures, a finite-difference
        # Jacobian of the whole residual map; a mode that failed is not tried again this frame
        modes = [cfg.jacobian]
        if cfg.jacobian == "broyden":
            modes.append("elastic")
        if cfg.jacobian != "fd" and meas.k <= self.fd_fallback_limit:
            modes.append("fd")
        newton = since_fd = 0
        norms = [np.sqrt(ev.merit(tol))]
        steps_seen = []
        all_modes = list(modes)
        rec = self.recruiter(criterion) if criterion is not None else None
        seen = getattr(rec, "switches", 0)
        while ev.score(tol) > 1.0 and meas.k:
            if getattr(rec, "switches", 0) != seen:
                # a recruitment structure switched to its criterion's lexicographic fallback
                # (minmax's slack): the iterate's residual under the new answers, and the
                # progress measured afresh from it
                seen = rec.switches
                ev = self.evaluate(model, frame, criterion, meas, ev.m, prev_state)
                state["its"] += 1
                history.append(ev.score(tol))
                norms, steps_seen, modes, since_fd = [np.sqrt(ev.merit(tol))], [], list(all_modes), 0
                if ev.score(tol) <= 1.0:
                    break
            if newton >= cfg.max_iterations:
                break
            newton += 1
            best = None
            while modes:
                best, C = self._attempt(model, frame, criterion, meas, cfg, ev, modes[0], C, state)
                if best is not None:
                    break
                modes.pop(0)
            if best is None and getattr(rec, "switches", 0) != seen:
                continue  # the trials were judged against an answer that has changed since
            if best is None:
                reason = "no step along the Newton directions reduced the residual"
                break
            if self._stalled(norms + [np.sqrt(best.merit(tol))]):
                reason = (f"stalled: ‖r/tol‖ decreased by less than {100 * self.stall_decrease:g} % "
                          f"in each of the last {self.stall_iterations} iterations")
                ev = best
                history.append(ev.score(tol))
                break
            steps_seen.append(best.m - ev.m)
            ev = best
            history.append(ev.score(tol))
            norms.append(np.sqrt(ev.merit(tol)))
            if modes[0] == "fd" and cfg.jacobian == "broyden":
                modes = ["broyden", "fd"]  # secant steps from the fresh muscle response
                since_fd = 0
            elif modes[0] != "fd" and "fd" in modes:
                since_fd += 1
                if self.fd_on_slow and offers and since_fd >= 3 and ev.score(tol) > 1.0 and \
                        newton < cfg.max_iterations and \
                        self._too_slow(norms, history[-1], cfg.max_iterations - newton):
                    # slow secant progress: offer a step with the muscles' response from finite
                    # differences over the scale of the last steps; kept if it does better
                    since_fd = 0
                    newton += 1
                    geo, scale = state.get("geo"), steps_seen[-1] if steps_seen else None
                    offer, C_fd = self._fd_attempt(model, frame, criterion, meas, cfg, ev, C, state,
                                                   h_scale=scale if self.fd_offer_secant else None,
                                                   lm=False)
                    if offer is not None:
                        better = offer.merit(tol) / ev.merit(tol) < (norms[-1] / norms[-2]) ** 2
                        if better:
                            C = C_fd
                        else:
                            state["geo"] = geo
                        steps_seen.append(offer.m - ev.m)
                        ev = offer
                        history.append(ev.score(tol))
                        norms.append(np.sqrt(ev.merit(tol)))
                    else:
                        state["geo"] = geo
        converged = ev.score(tol) <= 1.0
        diags = list(ev.state.warnings) + list(ev.rec.diagnostics) + list(ev.diags)
        return _Run(ev, converged, len(history), state["inner"], history, diags, reason, C,
                    state["its"] + state["fd"], m)

    @staticmethod
    def _carried_response(cfg, prev, k: int) -> np.ndarray:
        """(k, k) secant estimate of the muscles' response carried from the previous frame
        (``fdk_response``, "broyden" mode only), zeros when there is none of that size."""
        Cp = prev.extra.get("fdk_response") if cfg.jacobian == "broyden" and prev is not None else None
        if Cp is not None and np.shape(Cp) == (k, k):
            return np.array(Cp, dtype=float)
        return np.zeros((k, k))

    def _not_converged(self, model, frame, meas, cfg, ev, its, reason, diags) -> None:
        """F601 for a frame that did not converge: raised, or appended to ``diags`` with
        ``on_nonconvergence=warn``; with the out-of-range hint of `core.fdk.range_hint` for the
        elastic step (Sᵀ·K·S, or the concurrent solver's K_m) that would balance the residuals."""
        J = ev.Km if ev.Km is not None else self._jacobian(model, frame, None, meas, cfg, ev, "elastic")
        try:
            step = np.linalg.solve(J, ev.r)
        except (np.linalg.LinAlgError, ValueError):
            step = None
        cause = ("no FDK equilibrium: the muscles' pull growing with the displacement faster than the elastic "
                 "elements resist it (docs/fdk.md §7)")
        if its is None:  # timed out: the reason names the time limit
            hint = ""
        elif cfg.jacobian == "fd" and self.name == "fdk":
            hint = f"; the posture may have {cause}"
        else:
            hint = ("; try --solver fdk:jacobian=fd (finite differences of the whole map, the muscles re-recruited; "
                    f"docs/fdk.md §3), unless the posture has {cause}")
        d = nonconvergence(meas, ev.r, cfg.tolerance, its, frame.label, model.source or model.name,
                           "warning" if cfg.on_nonconvergence == "warn" else "error", reason, step=step,
                           hint=hint)
        if cfg.on_nonconvergence != "warn":
            raise SpinekitError(d)
        diags.append(d)

    #: FDK measures up to which a failed step falls back on a finite-difference Jacobian
    #: (one recruitment per measure)
    fd_fallback_limit: ClassVar[int] = 200

    def _attempt(self, model, frame, criterion, meas, cfg, ev, mode, C, state, J0=None):
        """One Newton iteration from ``ev`` with the Jacobian ``mode`` ("broyden": Sᵀ·K·S + C,
        "elastic": Sᵀ·K·S, "fd": finite differences, see `_fd_attempt`), inner steps at fixed
        muscle forces and backtracking. ``J0`` replaces Sᵀ·K·S as the Jacobian of the residual
        at fixed muscle forces (the finite-difference mode's estimate, geometric terms included).
        Returns (accepted Evaluation or None, updated C); counts recruitments in ``state``."""
        tol = cfg.tolerance
        source = model.source or model.name
        Jel = self._jacobian(model, frame, criterion, meas, cfg, ev, "elastic")
        if mode == "fd":
            return self._fd_attempt(model, frame, criterion, meas, cfg, ev, C, state)
        if J0 is None:
            newton_step(Jel, ev.r, meas, label=frame.label, source=source)  # F602 on Sᵀ·K·S
            J0 = Jel + state["geo"] if mode == "broyden" and state.get("geo") is not None else Jel
        Cm = C if mode == "broyden" else np.zeros_like(C)
        g_new = None
        try:
            dm = _held_step(cfg, J0 + Cm, ev.r, meas, label=frame.label, source=source, what=mode)
        except SpinekitError:
            Cm, J0 = np.zeros_like(C), Jel
            dm = _held_step(cfg, Jel, ev.r, meas, label=frame.label, source=source)
        if cfg.inner_iterations > 0:
            m_new, start, g_new, steps = self._inner(model, frame, meas, cfg, ev, J0, Cm, dm)
            state["inner"] += steps
        else:
            m_new, start = ev.m + limit_step(dm, cfg.step_limits(meas))[0], ev.state
        best, alpha = None, 1.0
        for _ in range(4 if cfg.line_search else 1):
            trial = ev.m + alpha * (m_new - ev.m)
            cand = self.try_evaluate(model, frame, criterion, meas, trial, start if alpha == 1.0 else ev.state, cfg)
            state["its"] += 1
            if cand is None:  # kinematics or muscles cannot reach this: shorter step
                alpha *= 0.5
                continue
            if mode == "broyden":  # secant update of the muscle response
                sv = trial - ev.m
                ss = float(sv @ sv)
                if ss > 0:
                    a = cand.r - g_new if (alpha == 1.0 and g_new is not None) else cand.r - ev.r - J0 @ sv
                    C = C + np.outer(a - C @ sv, sv) / ss
            if best is None or cand.merit(tol) < best.merit(tol):
                best = cand
            if not cfg.line_search or cand.merit(tol) < ev.merit(tol):
                break
            alpha *= 0.5
        if best is not None and cfg.line_search and best.merit(tol) >= ev.merit(tol):
            best = None
        return best, C

    #: trials (recruitments) of one Levenberg–Marquardt iteration before it gives up
    lm_trials: ClassVar[int] = 8
    #: offer a finite-difference step when the secant iterations are too slow (`_too_slow`)
    fd_on_slow: ClassVar[bool] = True
    #: those offers difference over the scale of the last step (a secant), not infinitesimally
    fd_offer_secant: ClassVar[bool] = True
    #: finite-difference step of the "fd" Jacobian, relative to the step limits
    fd_relative_step: ClassVar[float] = 1e-3

    #: the frame stops (F601, "stalled") when each of the last `stall_iterations` iterations
    #: decreased ‖r/tol‖ by less than the fraction `stall_decrease`
    stall_iterations: ClassVar[int] = 4
    stall_decrease: ClassVar[float] = 0.01

    def _stalled(self, norms) -> bool:
        n = self.stall_iterations
        if len(norms) <= n:
            return False
        tail = np.asarray(norms[-n - 1:])
        return bool(np.all(tail[1:] > (1.0 - self.stall_decrease) * tail[:-1]))

    @staticmethod
    def _too_slow(norms, score, left) -> bool:
        """Whether the rate of the last two steps (‖r/tol‖ per step) would not bring max|r_i|/tol_i
        to 1 in the ``left`` iterations: then the secant estimate of the muscles' response is
        refreshed by finite differences."""
        if len(norms) < 3 or norms[-3] <= 0:
            return False
        rate = (norms[-1] / norms[-3]) ** 0.5
        if rate >= 1.0:
            return True
        return np.log(max(score, 1.0)) / -np.log(rate) > left

    def _fd_attempt(self, model, frame, criterion, meas, cfg, ev, C, state, h_scale=None, lm=True):
        """One iteration with the finite-difference Jacobian J of the whole residual map
        (`_jacobian` "fd", muscles re-recruited), split into the muscles' response
        M = (∂r/∂f)·(∂f/∂m) — ∂r/∂f = (J_L·S)ᵀ, the lengthening of each muscle per unit FDK
        measure, ∂f/∂m the change of the recruited forces — and the rest J − M (elastic and
        geometric stiffness at fixed muscle forces). The Newton step J·δm = −r then goes through
        the inner steps at fixed muscle forces with C = M (as in "broyden" mode); when it does
        not reduce the residual, Levenberg–Marquardt on J (`_levenberg_marquardt`). C ← M is
        kept for the following secant iterations (and the next frame), J − M − Sᵀ·K·S as their
        estimate of the geometric stiffness. Returns (Evaluation or None, C)."""
        from spinekit.core.paths import path_set

        source = model.source or model.name
        J, dF = self._jacobian(model, frame, criterion, meas, cfg, ev, "fd", forces=True, h_scale=h_scale)
        state["fd"] += meas.k
        newton_step(J, ev.r, meas, label=frame.label, source=source, what="fd")  # F602 on J
        if dF.shape[0]:
            G = np.asarray(path_set(model).evaluate(ev.state.poses).jacobian @ ev.sens.S)  # (muscles, k)
            M = G.T @ dF
        else:
            M = np.zeros_like(J)
        state["geo"] = J - M - ev.Jel
        best, C2 = self._attempt(model, frame, criterion, meas, cfg, ev, "broyden", M.copy(), state,
                                 J0=J - M)
        if best is not None or not lm:
            return best, C2
        best = self._levenberg_marquardt(model, frame, criterion, meas, cfg, ev, J, state,
                                         self.lm_trials)
        return best, M

    def _levenberg_marquardt(self, model, frame, criterion, meas, cfg, ev, J, state, trials):
        """One Levenberg–Marquardt iteration on the whole residual map with the
        finite-difference Jacobian ``J`` (muscles re-recruited): in the scaled residual
        r̃ = r/tol and the column scaling D = ‖J̃_:,i‖ (Moré 1978),
        δm = argmin ‖r̃ + J̃·δm‖² + λ‖D·δm‖², limited to the step limits. λ starts at the
        value the last accepted step left (0 = the Newton step) and grows ×10 after a trial
        that does not reduce Σ(r_i/tol_i)² (or that kinematics or recruitment cannot reach);
        it shrinks ×10 after an accepted one. Returns the accepted Evaluation or None."""
        tol = cfg.tolerance
        limits = cfg.step_limits(meas)
        Js = J / tol[:, None]
        if cfg.hold is not None:  # held measures do not move
            Js[:, cfg.hold] = 0.0
        rs = ev.r / tol
        D = np.linalg.norm(Js, axis=0)
        D = np.where(D > 0, D, max(float(D.max(initial=0.0)), 1.0))
        lam = float(state.get("lm", 0.0))
        phi0 = ev.merit(tol)
        k = meas.k
        for _ in range(trials):
            A = np.vstack([Js, np.sqrt(lam) * np.diag(D)]) if lam > 0 else Js
            b = np.concatenate([-rs, np.zeros(k)]) if lam > 0 else -rs
            dm = np.linalg.lstsq(A, b, rcond=1e-12)[0]
            if cfg.hold is not None:  # lstsq leaves round-off on the zeroed columns
                dm[cfg.hold] = 0.0
            dm = limit_step(dm, limits)[0]
            cand = self.try_evaluate(model, frame, criterion, meas, ev.m + dm, ev.state, cfg)
            state["its"] += 1
            if cand is None:
                lam = max(10.0 * lam, 1e-4)
                continue
            if not cfg.line_search or cand.merit(tol) < phi0:
                state["lm"] = lam / 10.0 if lam > 1e-3 else 0.0
                return cand
            lam = max(10.0 * lam, 1e-4)
        state["lm"] = lam
        return None

    def _kinds(self, meas) -> dict | None:
        """Reaction kinds that differ from the assembly's (see fdk-concurrent)."""
        return None

    def _plain_start(self, model, frame, meas) -> np.ndarray | None:
        """The previous frame's values without extrapolation (None when there are none)."""
        prev = frame.previous
        disp = getattr(prev, "displacements", None) or {}
        if prev is None or not all(nm in disp for nm in meas.names):
            return None
        return np.array([disp[nm] for nm in meas.names], dtype=float)

    def _solution(self, model, frame, meas, cfg, ev, converged, its, inner, history, diags):
        disp = dict(zip(meas.names, map(float, ev.m)))
        from spinekit.core.contacts import consistent_equilibrium

        extra = {"state": ev.state, "elastic": ev.el,
                 "equilibrium": consistent_equilibrium(ev.eq, ev.rec.problem, self._kinds(meas)),
                 "fdk_residuals": dict(zip(meas.names, map(float, ev.r))),
                 "fdk_tolerances": dict(zip(meas.names, map(float, cfg.tolerance))),
                 "fdk_inner_steps": inner, "fdk_history": history, "fdk_time": frame.time}
        prev = frame.previous
        if prev is not None and getattr(prev, "displacements", None) and "fdk_time" in prev.extra:
            pm = prev.displacements
            if all(nm in pm for nm in meas.names):
                extra["fdk_previous"] = (prev.extra["fdk_time"], np.array([pm[nm] for nm in meas.names]))
        if ev.cc is not None:
            from spinekit.core.contacts import contact_extra

            extra.update(contact_extra(ev.cc, ev.rec, ev.k_reactions))
        residual = float(np.max(np.abs(ev.r), initial=0.0))
        return FrameSolution(ev.rec, converged, its, residual, disp, tuple(diags), extra)


__all__ = ["FDKSolver", "Evaluation", "singular_measures", "f602"]
