"""Solver `rigid`: kinematics → equilibrium assembly → recruitment, one pass per frame.

FDK measures are held at their neutral-posture values by supplementary drivers whose reactions
are unknowns (rigid joints in those directions); elastic elements contribute their forces at
the prescribed posture. Reactions are free variables (or eliminated by null-space projection
with ``eliminate_reactions=true``: same forces, smaller problem).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from spinekit.core.fdk import neutral_fdk_values
from spinekit.core.protocols import MAX_STIFFNESS_SCALE, FrameSolution, Solver


@dataclass
class ReactionsOnly:
    """Recruitment result of a model without muscles: the reactions balance the frame alone
    (least squares with a residual check, `spinekit.core.dynamics.inverse_dynamics`). Same
    fields as RecruitmentResult where the study reads them."""

    reactions_by_name: dict
    max_residual: float
    diagnostics: tuple = ()
    forces: tuple = ()
    activations: tuple = ()

    @property
    def problem(self):
        return self

    muscles: tuple = ()

    def reaction_forces(self) -> dict:
        return dict(self.reactions_by_name)

    def muscle_forces(self) -> dict:
        return {}


class RigidSolver(Solver):
    """One recruitment per frame with FDK measures held rigid (reactions on)."""

    name: ClassVar[str] = "rigid"
    description: ClassVar[str] = "kinematics, equilibrium and recruitment; FDK measures held rigid"
    settings_keys: ClassVar[frozenset[str]] = frozenset({"stiffness_scale"})

    def __init__(self, eliminate_reactions: bool = False, reserves: bool = False, stiffness_scale: float = 1.0,
                 cvxpy_solver: str = ""):
        self.eliminate_reactions = eliminate_reactions
        self.reserves = reserves
        self.stiffness_scale = stiffness_scale
        self.cvxpy_solver = cvxpy_solver

    def validate(self, source: str = "<plugins>") -> None:
        from spinekit.core.protocols import OptionProblems

        problems = OptionProblems(source)
        v = self.stiffness_scale
        problems.check(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                       and 0 < v <= MAX_STIFFNESS_SCALE,
                       f"solver '{self.name}': stiffness_scale must be a number in (0, {MAX_STIFFNESS_SCALE:g}] "
                       f"(as --stiffness-scale), got {v!r}")
        problems.raise_if_any()

    def recruiter(self, criterion):
        """One `Recruiter` (compiled CVXPY problems) per (criterion, cvxpy solver), kept on the
        instance across frames and runs; built with `recruiter_options`."""
        from spinekit.core.recruitment import Recruiter

        cache = self.__dict__.setdefault("_recruiters", {})
        key = (criterion, self.cvxpy_solver)
        if key not in cache:
            cache[key] = Recruiter(criterion, self.cvxpy_solver or None,
                                   eliminate_reactions=self.eliminate_reactions, **self.recruiter_options())
        return cache[key]

    def recruiters(self) -> tuple:
        """The `Recruiter`s this instance has built so far (one per criterion and cvxpy solver),
        e.g. to count their compiled problems (``compilations``)."""
        return tuple(self.__dict__.get("_recruiters", {}).values())

    def recruiter_options(self) -> dict:
        """Further `Recruiter` options of this solver (none: the Recruiter's defaults)."""
        return {}

    def reset_warm_starts(self, keep_fallbacks: bool = False) -> None:
        """Forget the Recruiters' previous solutions (their compiled problems are kept). The
        study calls this at the start of every run, so a run's numbers never depend on the runs
        this (cached) solver instance solved before; ``keep_fallbacks``: see
        `Recruiter.reset_warm_starts` (a frame solved afresh inside a run)."""
        for rec in self.recruiters():
            rec.reset_warm_starts(keep_fallbacks=keep_fallbacks)

    def kinematics(self, model, frame, fdk_values=None):
        """Kinematic state of ``frame`` (`kinematics.solve_frame`) with the FDK measures held at
        their neutral values or at ``fdk_values`` ("joint.measure" → m or rad), started from the
        previous frame's state."""
        from spinekit.core.kinematics import solve_frame

        prev = frame.previous.extra.get("state") if frame.previous is not None else None
        values = dict(neutral_fdk_values(model))
        if fdk_values:
            values.update(fdk_values)
        return solve_frame(model, frame.time, frame.variables, fdk_values=values, start=prev)

    def equilibrium(self, model, frame, state):
        """(Equilibrium, ElasticForces) of a kinematic state."""
        from spinekit.core.dynamics import assemble
        from spinekit.core.elastic import elastic_forces

        el = elastic_forces(model, state, scale=frame.settings.get("stiffness_scale", self.stiffness_scale))
        eq = assemble(model, state, extra_loads=frame.loads(state.poses), elastic=el.Q)
        return eq, el

    def recruit(self, eq, frame, criterion):
        """RecruitmentResult of an Equilibrium (the solver's Recruiter for ``criterion``)."""
        from spinekit.core.recruitment import RecruitmentProblem

        options = {"label": frame.label}
        if self.reserves:
            options["reserves"] = "all"
        problem = RecruitmentProblem.from_equilibrium(eq, **options)
        return self.recruiter(criterion).solve(problem)

    def solve_frame(self, model, frame, criterion) -> FrameSolution:
        """Kinematics, equilibrium C·f = d and recruitment of one frame, FDK measures held
        (their reactions carry the load); ``extra`` holds the state and elastic forces."""
        state = self.kinematics(model, frame)
        eq, el = self.equilibrium(model, frame, state)
        if not model.muscles and not self.reserves:
            # nothing to recruit: the reactions must balance the frame alone (with reserves
            # the Recruiter balances it with reactions and reserve actuators)
            from spinekit.core.dynamics import inverse_dynamics

            inv = inverse_dynamics(model, state, motors=None, extra_loads=frame.loads(state.poses), elastic=el.Q)
            rec = ReactionsOnly(inv.reactions, inv.residual, tuple(inv.warnings))
            return FrameSolution(rec, True, 1, inv.residual, {}, tuple(state.warnings) + rec.diagnostics,
                                 {"state": state, "elastic": el, "equilibrium": eq})
        rec = self.recruit(eq, frame, criterion)
        return FrameSolution(rec, True, 1, rec.max_residual, {}, tuple(state.warnings) + tuple(rec.diagnostics),
                             {"state": state, "elastic": el, "equilibrium": eq})
