"""Muscle recruitment: the problem of one frame and its cached CVXPY solve.

The equilibrium of a frame, assembled by ``core.dynamics``, is

    C_muscle · f  +  C_reaction · λ  (+ R · r)  =  d          (m equations, N or N·m)

with muscle forces f (n,) in N, ``0 ≤ f`` (``f ≤ N`` when the criterion's ``upper_bound`` is
on), reactions λ (k,) free — or ``≥ 0`` for the columns flagged ``unilateral`` (contact) — and
optional reserve actuators r (one per named equation, or given columns) with a large penalty.
A criterion (:class:`spinekit.core.protocols.Criterion`) chooses f by minimising G(u) over the
activations u = f/N. The CVXPY problem is written once per problem *structure* with
``cp.Parameter`` (DPP) and re-solved per frame with new values.

Typical use, e.g. in a solver plugin (the whole glue is a few lines)::

    from spinekit.core.recruitment import Recruiter, RecruitmentProblem
    recruiter = Recruiter("polynomial:p=3")            # once; keeps compiled problems
    problem = RecruitmentProblem(C_muscle=Cm, d=d, strength=N, C_reaction=Cr,
                                 equations=eq_names, muscles=muscle_names,
                                 reactions=reaction_names, label="frame 3 (t = 0.2 s)")
    # or, from the engine's assembly:  RecruitmentProblem.from_equilibrium(eq, label=...)
    result = recruiter.solve(problem)                   # raises SpinekitError R501/R502/R503
    result.forces, result.reactions, result.residual, result.diagnostics

Structure = sizes, sparsity patterns (the *stored* pattern of scipy.sparse inputs, explicit
zeros included; the nonzero pattern of dense arrays), unilateral and reserve layout, the
criterion's options, the solver and the elimination flag. Keep the assembled pattern stable
from frame to frame (store structural zeros) and every frame after the first is a re-solve.

Reaction elimination (``eliminate_reactions=True``) projects the equations onto the left null
space of the free reaction columns, computed per connected block of those columns (so a
reaction that touches few equations keeps the projection sparse), solves for the muscles (and
unilateral reactions and reserves) only, and recovers λ by least squares afterwards. It gives
the same forces as keeping λ free (tested). It pays off when the free reactions are local; a
serial chain whose joint reactions couple every body yields one dense block instead. The
projected problem can be numerically harder: when a solve with elimination fails (``R502``) it
is solved again with the reactions as variables, and that structure stays so until
``reset_warm_starts()`` (``cache_info()["elimination_fallbacks"]``; minmax's second pass on the
thoracolumbar models needs it).

Every solve checks the solver status: an infeasible frame raises ``R501`` naming the worst
equations with their residual from a bounded least-squares fit (f within bounds), an inaccurate
or failed one ``R502`` (residual per equation when a point is available), a missing or
unsuitable solver ``R503``; a result is returned only when the equilibrium residual is below
``atol + rtol·scale`` in every equation.

After the solve, criteria that offer ``polish_terms`` (smooth separable stages: polynomial,
quadratic, minmax's second pass) are *polished* to the exact optimum (answers match closed
forms to ≈1e-12 instead of the interior point's ≈sqrt(tolerance)). A single-stage criterion
(polynomial, quadratic) is polished in multiplier space (``_kkt_newton``): for equation
multipliers ν the activations u(ν) are the exact minimisers of the Lagrangian, a semismooth
Newton method on the concave dual finds the active set (idle and saturated muscles), a Newton
method on the free muscles then balances the equations to round-off, and multipliers with the
right signs certify the result (a small LP picks them when they are not unique). Nearly idle
muscles — an interior point leaves many at 1e-8…1e-5 where the exact optimum has zeros — no
longer derail it. Minmax's second pass keeps the active-set Newton polish in u and its first
pass is then made exact from the active set (``_tighten``). Finally the equilibrium is
*refined*: minimum-norm corrections weighted by each variable's room to its bounds remove the
solver's feasibility error (variables on a bound take part, moving away from it).

**Fast path** (``Recruiter(fast_path=True)``, the default). Studies are frame series — motions,
FDK iterations on one frame, sweeps — so a structure solved before is first solved from that
solve's multipliers (and its linear extrapolation from the two solves before, whichever balances
better; if that run does not verify, once more from the previous multipliers alone): the same
multiplier-space Newton method, no CVXPY call, a few milliseconds at spine size. Its answer is
accepted only when the KKT conditions verify (equilibrium ≤ 1e-3 of the tolerance, bounds,
stationarity of the free muscles, signs of the multipliers of the bounds, of the contacts out of
contact and of idle reserves); otherwise the frame *falls back* to the interior point (counted
in ``Recruiter.fallbacks``, ``result.fallback``). ``result.path`` says which path answered
(``"interior point"`` or ``"warm active set"``). It applies to single-stage criteria with
``polish_terms`` and the default reserve cost; LP criteria (linear, minmax) always take the
interior point. The answer does not depend on the path beyond round-off (≈1e-10 relative,
tested), and the same sequence of problems gives the same output; an identical repeated
problem returns the previous answer unchanged.

Files: `problem.py` (`RecruitmentProblem`, `RecruitmentResult`), `recruiter.py` (`Recruiter`:
compile, solve, fall back, conclude; `recruit`), `activeset.py` (the exact active-set methods
`Recruiter` inherits: polish, multiplier-space Newton, fast path, cap tightening, refinement).
"""

from spinekit.core.recruitment.activeset import SeparableTerms
from spinekit.core.recruitment.problem import RecruitmentProblem, RecruitmentResult
from spinekit.core.recruitment.recruiter import (CLASS_DEFAULTS, SOLVER_DEFAULTS, SOLVER_SKILLS, WIDEN_LIMIT,
                                              Recruiter, recruit)

__all__ = ["RecruitmentProblem", "RecruitmentResult", "Recruiter", "recruit", "SeparableTerms",
           "SOLVER_DEFAULTS", "SOLVER_SKILLS", "CLASS_DEFAULTS", "WIDEN_LIMIT"]
