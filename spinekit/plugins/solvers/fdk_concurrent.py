"""Solver `fdk-concurrent`: one convex program per linearisation with the FDK increments beside
the muscle activations (close in spirit to OpenSim-JAM's COMAK; docs/fdk.md).

At the current FDK values m (posture q), the elastic forces are linearised along the FDK
measures: moving them by δm moves the bodies by S·δm (S = dq/dm from Φ_q·S = E_fdk) and changes
the elastic generalized forces by −K·S·δm (K the exact elastic tangent stiffness), so the
equilibrium at m + δm is, to first order,

    C_muscle·f + C_reaction'·λ − K·S·δm = d(q)            (C_reaction': no FDK columns)

The increments are free variables of the recruitment, written in force units: ρ = −K_m·δm with
K_m = Sᵀ·K·S, so their columns are G = K·S·K_m⁻¹ and SᵀG = I — in the FDK directions ρ acts
exactly like the supplementary reaction of the iterative solver, while the rest of G carries the
elastic coupling of the FDK measures into the other equations (the driven directions the muscles
balance). The columns are named after the FDK measures, so the study adds ρ to the elastic force
of each FDK measure (the linearised elastic force at m + δm). ρ is also the residual: when every
|ρ_i| ≤ tol_i the frame has converged. Otherwise m ← m + δm (δm = −K_m⁻¹ρ, limited to
``max_step`` / ``max_step_rotation``), the posture is solved again and the problem re-linearised.

A step that increases the residual is taken back and the step limit halved (a trust region
kept per frame); a step that decreases it doubles the limit again, up to the options' values.
The recruitment problem keeps one structure across iterations and frames: G is stored with every
entry on the rows of the bodies that elastic elements touch (K is zero elsewhere), explicit
zeros included, so the CVXPY problem is compiled once per model.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from spinekit.core.cache import per_model
from spinekit.core.errors import SpinekitError
from spinekit.core.fdk import limit_step, sensitivity, singular_measures, f602
from spinekit.core.protocols import FrameSolution
from spinekit.plugins.solvers.fdk import Evaluation, FDKSolver

KIND = "fdk-linearised"


class ConcurrentFDKSolver(FDKSolver):
    """FDK increments as free variables of one convex program, re-linearised until they settle.
    The options are those of `fdk` but ``inner_iterations``, ``restart`` and ``partition``, which
    only `fdk` has (its Newton steps between recruitments, its restarts and partitioned search);
    given here they are P703."""

    name: ClassVar[str] = "fdk-concurrent"
    description: ClassVar[str] = ("concurrent FDK: FDK increments beside the muscle activations in one "
                                  "convex program, elasticity linearised and re-linearised (COMAK-like)")
    settings_keys: ClassVar[frozenset[str]] = FDKSolver.settings_keys - {"fdk_inner_iterations"}
    #: what `fdk`'s code paths shared with this solver read of the options it does not have
    inner_iterations: ClassVar[int] = 10
    restart: ClassVar[bool] = False
    partition: ClassVar[bool] = False

    def __init__(self, tolerance: float | None = None, max_iterations: int = 40, max_step: float = 0.005,
                 max_step_rotation: float = 0.1, line_search: bool = True, on_nonconvergence: str = "error",
                 jacobian: str = "broyden", extrapolate: bool = True, contacts: bool = False,
                 eliminate_reactions: bool = True, reserves: bool = False, stiffness_scale: float = 1.0,
                 cvxpy_solver: str = "", time_limit: float = 0.0):
        super().__init__(tolerance=tolerance, max_iterations=max_iterations, max_step=max_step,
                         max_step_rotation=max_step_rotation, line_search=line_search,
                         on_nonconvergence=on_nonconvergence, jacobian=jacobian, extrapolate=extrapolate,
                         contacts=contacts, eliminate_reactions=eliminate_reactions, reserves=reserves,
                         stiffness_scale=stiffness_scale, cvxpy_solver=cvxpy_solver, time_limit=time_limit)
        for key in ("inner_iterations", "restart", "partition"):  # not options here: the class data
            del self.__dict__[key]

    def _kinds(self, meas) -> dict:
        return {nm: KIND for nm in meas.names}

    # -- linearised columns ---------------------------------------------------------------

    def _row_mask(self, model) -> np.ndarray:
        """(6n,) rows that K·(…) can reach: the bodies of every elastic element (structural, so
        G keeps one stored pattern — every entry on these rows — across iterations and frames)."""
        return per_model(model, "fdk_concurrent_row_mask", lambda: _elastic_rows(model))

    def linearised_columns(self, model, meas, el, sens, frame) -> tuple[sp.csc_array, np.ndarray]:
        """(G sparse (6n × k) on the stored pattern, K_m (k × k)); F602 if K_m is singular."""
        Km = sens.reduced(el.K)
        bad = singular_measures(Km, meas.names)
        if bad:
            raise SpinekitError(f602(meas, bad, frame.label, model.source or model.name, solver=self.name))
        KS = el.K @ sens.S
        try:
            G = sla.solve(Km.T, KS.T, check_finite=False).T  # K·S·K_m⁻¹
        except (sla.LinAlgError, ValueError):
            raise SpinekitError(f602(meas, list(meas.names), frame.label,
                                     model.source or model.name, solver=self.name)) from None
        rows = self._row_mask(model)
        if np.any(G[~rows] != 0.0):  # cannot happen (K is zero there); keep every row then
            rows = np.ones_like(rows)
        sel = np.flatnonzero(rows)
        k = G.shape[1]
        data = G[sel].T.reshape(-1)  # column-major over the selected rows
        indices = np.tile(sel.astype(np.int64), k)
        indptr = (np.arange(k + 1) * sel.size).astype(np.int64)
        Gs = sp.csc_array((data, indices, indptr), shape=G.shape)
        return Gs, Km

    def _evaluate(self, model, frame, criterion, meas, m, start) -> Evaluation:
        """Kinematics at m, linearisation, and the convex program; ``r`` = ρ (k,)."""
        if meas.k == 0:
            return super()._evaluate(model, frame, criterion, meas, m, start)
        state = self._kinematics(model, frame, meas, m, start)
        eq, el = self.equilibrium(model, frame, state)
        sens = sensitivity(model, state, meas)
        G, Km = self.linearised_columns(model, meas, el, sens, frame)
        keep = np.array([kd != "fdk" for kd in eq.reaction_kinds], dtype=bool)
        Cr = sp.csc_array(eq.C_reaction)[:, np.flatnonzero(keep)]
        C = sp.csc_array(sp.hstack([Cr, G], format="csc"))
        names = tuple(nm for nm, k in zip(eq.reaction_names, keep) if k) + tuple(meas.names)
        if self.contacts and model.contacts:
            from spinekit.core.contacts import recruit_with_contacts

            rec, cc, diags = recruit_with_contacts(self, model, eq, state, frame, criterion,
                                                   C_reaction=C, reaction_names=names)
        else:
            from spinekit.core.recruitment import RecruitmentProblem

            options = {"label": frame.label, "source": model.source or model.name}
            if self.reserves:
                options["reserves"] = "all"
            problem = RecruitmentProblem(C_muscle=eq.C_muscle, d=eq.d, strength=eq.strengths,
                                         muscle_data=eq.muscle_data,
                                         equations=eq.equation_names, muscles=eq.muscle_names,
                                         C_reaction=C, reactions=names, **options)
            rec, cc, diags = self.recruiter(criterion).solve(problem), None, ()
        k0 = C.shape[1] - meas.k
        rho = np.asarray(rec.reactions[k0:k0 + meas.k], dtype=float)
        ev = Evaluation(np.asarray(m, float).copy(), state, eq, el, rec, rho, cc, tuple(diags),
                        C.shape[1], sens)
        ev.Km = Km
        return ev

    # -- the frame ------------------------------------------------------------------------

    def _solve_frame(self, model, frame, criterion) -> FrameSolution:
        meas, cfg = self.settings(model, frame)
        prev = frame.previous
        prev_state = prev.extra.get("state") if prev is not None else None
        if meas.k == 0:
            return super()._solve_frame(model, frame, criterion)
        m, ev = self.first_evaluation(model, frame, criterion, meas, prev_state)
        tol = cfg.tolerance
        limits = cfg.step_limits(meas)
        trust = 1.0
        its = 1
        history = [ev.score(tol)]
        reason = ""
        # secant correction of the increments' Jacobian dρ/dm ≈ K_m + Cs (what the linearisation
        # misses: muscle geometry, gravity, reactions); carried over from the previous frame
        Cs = self._carried_response(cfg, prev, meas.k)
        while ev.score(tol) > 1.0:
            if its >= cfg.max_iterations:
                break
            try:
                dm = -np.linalg.solve(ev.Km + Cs, ev.r)
            except np.linalg.LinAlgError:
                Cs[:] = 0.0
                dm = -np.linalg.solve(ev.Km, ev.r)
            if not np.all(np.isfinite(dm)):
                Cs[:] = 0.0
                dm = -np.linalg.solve(ev.Km, ev.r)
            step, _ = limit_step(dm, trust * limits)
            cand = self.try_evaluate(model, frame, criterion, meas, ev.m + step, ev.state, cfg)
            its += 1
            if cand is None:
                trust *= 0.5
                if trust < 1e-3:
                    reason = "the linearised program could not be solved near this posture"
                    break
                continue
            if cfg.jacobian == "broyden":
                ss = float(step @ step)
                if ss > 0:
                    y = cand.r - ev.r
                    Cs = Cs + np.outer(y - (ev.Km + Cs) @ step, step) / ss
            if cfg.line_search and cand.merit(tol) >= ev.merit(tol):
                trust *= 0.5  # re-linearise from the better point with a smaller step
                history.append(cand.score(tol))
                if trust < 1e-3:
                    reason = "the increments did not settle (trust region collapsed)"
                    break
                continue
            ev = cand
            trust = min(1.0, 2.0 * trust)
            history.append(ev.score(tol))
        converged = ev.score(tol) <= 1.0
        diags = list(ev.state.warnings) + list(ev.rec.diagnostics) + list(ev.diags)
        if not converged:
            self._not_converged(model, frame, meas, cfg, ev, its, reason, diags)
        sol = self._solution(model, frame, meas, cfg, ev, converged, its, 0, history, diags)
        if cfg.jacobian == "broyden":
            sol.extra["fdk_response"] = Cs
        return sol


def _elastic_rows(model) -> np.ndarray:
    """(6n,) mask of the rows of the bodies of every elastic element."""
    idx = {b: i for i, b in enumerate(model.body_names)}
    bodies = set()
    for bu in model.bushings:
        if bu.joint:
            j = model.joint_map[bu.joint]
            bodies |= {j.parent, j.child}
        else:
            bodies |= {bu.parent, bu.child}
    for sp_ in model.springs:
        bodies |= {sp_.a.body, sp_.b.body}
    for ts in model.torsional_springs:
        j = model.joint_map[ts.joint]
        bodies |= {j.parent, j.child}
    mask = np.zeros(6 * len(model.bodies), dtype=bool)
    for b in bodies:
        if b in idx:
            mask[6 * idx[b]: 6 * idx[b] + 6] = True
    return mask
