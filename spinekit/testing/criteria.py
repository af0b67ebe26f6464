"""Conformance suite every recruitment criterion must pass (a pytest module; needs pytest).

Parametrised over the registry's criteria — the built-ins and every third-party criterion
installed through the ``spinekit.criteria`` entry-point group — or only those named in the
environment variable ``SPINEKIT_CRITERIA`` (comma-separated). A plugin author runs it with
their package installed::

    SPINEKIT_CRITERIA=energy python -m pytest -p no:cacheprovider --pyargs spinekit.testing.criteria

(spinekit's own tests run it through ``tests/test_criteria_conformance.py``, which adds example
third-party criteria installed from temporary distributions.)

Checks: the declared class data (and that the compiled stages create only the declared
cones, linear ones for ``lp``/``qp`` stages, no quadratic term in an ``lp`` stage); every
option, set to another value, is stored under its own name (``get_params``), shows in
``spec()`` and changes equality and hash, and the spec string
round-trips; the constructor only stores its options; DCP/DPP formulation; on random feasible
problems the equilibrium residual is below 1e-6 N, bounds hold, the answer is no worse than any
feasible point we can construct and not improved by feasible perturbations along the
equilibrium's null space (optimality of a convex problem), the same answer comes twice, the
problem is compiled once per structure and re-used, reaction elimination gives the same
optimum, infeasible frames raise R501 naming the equation, reserve actuators take the load the
muscles cannot, unilateral reactions stay ≥ 0.

The checks that solve run twice (``path`` fixture): ``full`` with the Recruiter's fast path off
(the interior point every call) and ``fast``, where the Recruiter first solves a nearby frame of
the same structure so the checked solve starts from that frame's solution (the warm active-set
fast path, for criteria that offer ``polish_terms``). Sequences of slowly varying frames must
give the same forces on both paths (1e-8 relative), a frame whose set of idle muscles changes a
lot must still give the right answer (through the interior-point fallback when the fast path
does not verify), and the same sequence must give the same output every time.

Fixtures to override when re-using the tests in another module: ``plugin_registry`` (the
:class:`~spinekit.core.registry.Registry` that creates the criteria) and ``plugin_name`` (the
parametrised criterion name).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from spinekit.core.errors import SpinekitError
from spinekit.core.recruitment import Recruiter, RecruitmentProblem
from spinekit.testing._suite import (check_constructor_only_stores, check_options_round_trip, fixtures,
                                      plugin_names)


def criterion_names() -> list[str]:
    """``SPINEKIT_CRITERIA`` (comma-separated) or every criterion the registry lists."""
    return plugin_names("criteria", "SPINEKIT_CRITERIA")


plugin_registry, plugin_name, make = fixtures("criteria", "SPINEKIT_CRITERIA")


@pytest.fixture(params=["full", "fast"])
def path(request):
    """``full``: fast path off; ``fast``: the checked solve starts warm (see module docs)."""
    return request.param


_RECRUITERS: dict = {}


def recruiter(crit, **kw) -> Recruiter:
    """Shared Recruiters (compiled problems are re-used across tests: keeps the suite fast)."""
    key = (crit.structure(), tuple(sorted(kw.items())))
    if key not in _RECRUITERS:
        _RECRUITERS[key] = Recruiter(crit, **kw)
    return _RECRUITERS[key]


def nearby(prob: RecruitmentProblem, amount: float = 0.02) -> RecruitmentProblem:
    """The same structure with slightly different values (the previous frame of a motion)."""
    C = prob.C_muscle
    if sp.issparse(C):
        C = C.copy()
        C.data = C.data * (1.0 + amount * np.sin(np.arange(C.data.size)))
    else:
        C = C * (1.0 + amount * np.sin(np.arange(C.size).reshape(C.shape)))
    return dataclasses.replace(prob, C_muscle=C, d=prob.d * (1.0 + amount),
                               label=(prob.label + " (nearby)").strip())


def solve(crit, prob: RecruitmentProblem, path: str, **kw):
    """Solve with a shared Recruiter on the given path (see the module docstring)."""
    rec = recruiter(crit, fast_path=(path == "fast"), **kw)
    if path == "fast":
        try:
            rec.solve(nearby(prob))
        except SpinekitError:
            pass  # (infeasible frames: the nearby one is infeasible too)
    return rec.solve(prob)


def smooth(crit) -> bool:
    """Does the criterion offer the fast path (one smooth separable stage)?"""
    return len(crit.objectives(*_uw())) == 1 and crit.polish_terms(0, np.ones(3), []) is not None


def _uw():
    import cvxpy as cp

    return cp.Variable(3, nonneg=True), cp.Parameter(3, nonneg=True, value=np.ones(3))


# ----------------------------------------------------------------------------- problems
def random_problem(seed: int, m: int = 6, n: int = 14, k: int = 3, unilateral=None,
                   volume: bool = True, scale: float = 1.0):
    """A feasible sparse problem with known feasible point (u0, lam0), u0 in (0.05, 0.5)."""
    rng = np.random.default_rng(seed)
    C = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.6)
    C[rng.integers(0, m, n), np.arange(n)] = rng.normal(size=n)  # no empty muscle column
    Cr = np.zeros((m, k))
    for j in range(k):  # local reactions touching 2 equations each
        rows = rng.choice(m, 2, replace=False)
        Cr[rows, j] = rng.normal(size=2)
    N = rng.uniform(50, 500, n) * scale
    u0 = rng.uniform(0.05, 0.5, n)
    lam0 = rng.normal(size=k) * 20
    if unilateral is not None:
        lam0[list(unilateral)] = np.abs(lam0[list(unilateral)])
    d = C @ (N * u0) + Cr @ lam0
    data = {"volume": rng.uniform(1e-5, 3e-4, n)} if volume else {}
    prob = RecruitmentProblem(C_muscle=sp.csc_array(C), d=d, strength=N,
                              C_reaction=sp.csc_array(Cr), unilateral=unilateral,
                              equations=[f"B{i // 6}.{'FM'[i % 6 // 3]}{'xyz'[i % 3]}" for i in range(m)],
                              muscles=[f"m{i}" for i in range(n)], muscle_data=data)
    return prob, u0, lam0


def feasible_points(prob: RecruitmentProblem, u0, lam0, count: int, seed: int, upper: bool):
    """Feasible activations: u0 moved along the null space of [A, Cr], kept within bounds."""
    rng = np.random.default_rng(seed)
    A = prob.muscle_matrix.toarray()
    Cr = prob.C_reaction.toarray() if sp.issparse(prob.C_reaction) else prob.C_reaction
    M = np.hstack([A, Cr])
    _, s, Vt = np.linalg.svd(M)
    Z = Vt[int(np.sum(s > 1e-10 * s[0])):].T
    x0 = np.concatenate([u0, lam0])
    pts = [u0]
    uni = np.flatnonzero(prob.unilateral)
    while len(pts) < count:
        step = Z @ rng.normal(size=Z.shape[1])
        x = x0 + 0.3 * step / max(np.max(np.abs(step[:prob.n])), 1e-12) * np.min(u0)
        u = x[:prob.n]
        if np.all(u >= 0) and (not upper or np.all(u <= 1)) and np.all(x[prob.n:][uni] >= 0):
            pts.append(u)
    return pts


def check_solution(prob, res, crit, tol=1e-6):
    """Equilibrium by name, bounds, array shapes and names."""
    assert res.forces.shape == (prob.n,) and res.reactions.shape == (prob.k,)
    r = prob.residual(res.forces, res.reactions, res.reserves)
    assert np.max(np.abs(r)) < tol, f"equilibrium residual {np.max(np.abs(r))} N"
    assert np.max(np.abs(res.residual - r)) < 1e-9
    assert np.all(res.forces >= -1e-9 * prob.strength)
    if getattr(crit, "upper_bound", False):
        assert np.all(res.forces <= prob.strength * (1 + 1e-9))
    assert np.all(res.reactions[prob.unilateral] >= -1e-9)
    np.testing.assert_allclose(res.activations, res.forces / prob.strength, rtol=1e-12)
    assert set(res.muscle_forces()) == set(prob.muscles)


def variants(make) -> list:
    """Default options plus upper_bound / weight variants the criterion accepts."""
    base = make()
    out = [base]
    opts = type(base).option_defaults()
    if "upper_bound" in opts:
        out.append(make("upper_bound=" + ("false" if base.upper_bound else "true")))
    if "weight" in opts:
        out.append(make("weight=volume"))
    return out


# ----------------------------------------------------------------------------- the suite
def test_declares_protocol_data(make):
    crit = make()
    assert crit.name and isinstance(crit.description, str)
    assert crit.problem_class in ("lp", "qp", "conic")
    assert crit.solvers and all(isinstance(s, str) for s in crit.solvers)
    assert isinstance(crit.cones, tuple)


def test_spec_round_trip(make, plugin_registry):
    for crit in variants(make):
        again = plugin_registry.criterion(crit.spec())
        assert again == crit and again.get_params() == crit.get_params()


def test_every_option_round_trips_through_spec(make, plugin_registry):
    """Each option set to another value is stored under its own name (get_params), shows in
    spec() and changes equality and hash (the Recruiter caches are keyed by the criterion)."""
    check_options_round_trip(make, plugin_registry.criterion)


def test_constructor_only_stores(make):
    """scikit-learn rule: __init__ stores each option under its own name and does nothing else."""
    check_constructor_only_stores(type(make()))


def test_formulation_is_dcp_and_dpp(make):
    prob, _, _ = random_problem(0)
    for crit in variants(make):
        rec = recruiter(crit)
        rec.solve(prob)
        stages = rec.compiled_problems(prob)
        assert stages, "compiled problem not cached"
        for p in stages:
            assert p.is_dcp() and p.is_dpp(), f"{crit.spec()} is not DPP"


#: cvxpy's cone kinds (fields of its ConeDims), as named in a criterion's ``cones``
CONE_KINDS = ("zero", "nonneg", "exp", "soc", "psd", "p3d", "pnd")


def check_declared_formulation(crit, prob) -> None:
    """The compiled problem of every stage creates only the cones the criterion declares in
    ``cones``; a stage of class ``lp`` or ``qp`` (``stage_classes``, else ``problem_class``)
    has linear cones only, and an ``lp`` stage no quadratic objective (the solver choice per
    stage relies on both)."""
    import cvxpy as cp

    rec = recruiter(crit)
    rec.solve(prob)
    classes = tuple(getattr(crit, "stage_classes", ()) or ())
    for s, p in enumerate(rec.compiled_problems(prob)):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY")
            data = p.get_problem_data(cp.CLARABEL)[0]
        dims = data["dims"]
        created = {k for k in CONE_KINDS if getattr(dims, k, 0)}
        assert created <= set(crit.cones), \
            f"{crit.spec()}, stage {s + 1}: creates cones {sorted(created - set(crit.cones))} not in its cones {crit.cones}"
        cls = classes[min(s, len(classes) - 1)] if classes else crit.problem_class
        if cls in ("lp", "qp"):
            assert created <= {"zero", "nonneg"}, f"{crit.spec()}, stage {s + 1} ({cls}): creates {sorted(created)}"
        if cls == "lp":
            P = data.get("P")
            assert P is None or P.nnz == 0 or not np.any(P.data), \
                f"{crit.spec()}, stage {s + 1} is declared lp but has a quadratic objective"


def test_declared_cones_and_class_match_the_compiled_problem(make):
    prob, _, _ = random_problem(0)
    for crit in variants(make):
        check_declared_formulation(crit, prob)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_optimal_balanced_within_bounds(make, seed, path):
    prob, u0, lam0 = random_problem(seed)
    for crit in variants(make):
        res = solve(crit, prob, path)
        check_solution(prob, res, crit)
        w = crit.muscle_weights(prob)
        g = crit.value(res.activations, w)
        tol = 1e-7 * (1 + abs(g))
        # global: no feasible point we can construct is better (convex problem)
        for u in feasible_points(prob, u0, lam0, 12, seed, crit.upper_bound):
            assert g <= crit.value(u, w) + tol
        # local: feasible perturbations of the interior muscles along the null space
        u = res.activations
        ub = 1.0 if crit.upper_bound else np.inf
        inner = np.flatnonzero((u > 1e-6) & (u < ub - 1e-6))
        if inner.size:
            M = np.hstack([prob.muscle_matrix.toarray()[:, inner], prob.C_reaction.toarray()])
            _, s, Vt = np.linalg.svd(M)
            Z = Vt[int(np.sum(s > 1e-10 * s[0])):].T
            rng = np.random.default_rng(seed)
            for _ in range(6 if Z.shape[1] else 0):
                du = (Z @ rng.normal(size=Z.shape[1]))[:inner.size]
                du /= max(np.max(np.abs(du)), 1e-300)
                t = 0.5 * min(np.min(u[inner]), np.min(ub - u[inner]) if np.isfinite(ub) else 1.0)
                for sign in (1.0, -1.0):
                    v = u.copy()
                    v[inner] += sign * t * 1e-2 * du
                    assert g <= crit.value(v, w) + tol


def test_deterministic(make, path):
    prob, _, _ = random_problem(4)
    crit = make()
    rec = recruiter(crit, fast_path=(path == "fast"))
    a, b = rec.solve(prob), rec.solve(prob)
    np.testing.assert_array_equal(a.forces, b.forces)
    np.testing.assert_array_equal(a.reactions, b.reactions)
    c = Recruiter(make(), fast_path=(path == "fast")).solve(prob)  # a fresh compile: same answer
    np.testing.assert_allclose(c.forces, a.forces, rtol=1e-7, atol=1e-7 * prob.strength.max())


def test_compiled_once_per_structure(make, path):
    crit = make()
    rec = Recruiter(crit, fast_path=(path == "fast"))
    probs = [random_problem(10, scale=1.0 + 0.1 * i)[0] for i in range(3)]
    # same structure, new values every frame
    results = [rec.solve(p) for p in probs]
    assert [r.compiled for r in results] == [True, False, False]
    assert rec.compilations == 1 and rec.hits == 2
    stages = rec.compiled_problems(probs[0])
    assert all(a is b for a, b in zip(stages, rec.compiled_problems(probs[2])))
    for p, r in zip(probs, results):
        check_solution(p, r, crit)
    other = random_problem(11)[0]  # another sparsity pattern: compiled again
    rec.solve(other)
    assert rec.compilations == 2


def test_elimination_gives_the_same_optimum(make, path):
    prob, _, _ = random_problem(5)
    crit = make()
    a = solve(crit, prob, "full")
    b = solve(crit, prob, path, eliminate_reactions=True)
    check_solution(prob, b, crit)
    w = crit.muscle_weights(prob)
    ga, gb = crit.value(a.activations, w), crit.value(b.activations, w)
    assert abs(ga - gb) <= 1e-7 * (1 + abs(ga))


def test_infeasible_raises_r501_naming_the_equation(make, path):
    n = 5
    C = np.vstack([np.full(n, 0.05), np.linspace(-1, 1, n)])
    prob = RecruitmentProblem(C_muscle=C, d=[-30.0, 0.0], strength=np.full(n, 400.0),
                              equations=["L4L5.Mz", "L4L5.Fx"], label="frame 7")
    if path == "fast":  # a feasible frame of this structure first, then the infeasible one
        recruiter(make(), fast_path=True).solve(dataclasses.replace(prob, d=[30.0, 0.0]))
    with pytest.raises(SpinekitError) as exc:
        recruiter(make(), fast_path=(path == "fast")).solve(prob)
    d = exc.value.diagnostics[0]
    assert d.code == "R501" and "L4L5.Mz" in d.message and "frame 7" in d.message
    assert "L4L5.Fx" not in d.message


def test_reserves_take_what_muscles_cannot(make, path):
    n = 5
    C = np.vstack([np.full(n, 0.05), np.linspace(-1, 1, n)])
    prob = RecruitmentProblem(C_muscle=C, d=[-30.0, 0.0], strength=np.full(n, 400.0),
                              equations=["L4L5.Mz", "L4L5.Fx"], reserves=["L4L5.Mz"])
    if path == "fast":  # reserves idle in the frame before: the fast path must notice they are needed
        ok = recruiter(make(), fast_path=True).solve(dataclasses.replace(prob, d=[30.0, 0.0]))
        assert np.all(np.abs(ok.reserves) < 1e-6)
    res = recruiter(make(), fast_path=(path == "fast")).solve(prob)
    assert res.reserves[0] == pytest.approx(-30.0, abs=1e-6)
    assert any(d.code == "R504" and "reserve:L4L5.Mz" in d.message for d in res.diagnostics)
    assert np.max(np.abs(res.residual)) < 1e-6


def test_unilateral_reactions_stay_non_negative(make, path):
    prob, _, _ = random_problem(6, unilateral=[0, 1])
    crit = make()
    res = solve(crit, prob, path)
    check_solution(prob, res, crit)
    assert np.all(res.reactions[[0, 1]] >= -1e-9)


# ----------------------------------------------------------------------------- frame series
def frame_sequence(seed: int, count: int, step: float = 0.15, unilateral=None) -> list:
    """``count`` problems of one structure varying slowly, as the frames of a motion: every
    coefficient (±2 %) and every muscle's share of the load (±30 %) follows a sine of its own
    phase, advancing ``step`` rad per frame."""
    base, u0, lam0 = random_problem(seed, unilateral=unilateral)
    rng = np.random.default_rng(seed + 100)
    C0 = base.C_muscle
    pc = rng.uniform(0, 2 * np.pi, C0.data.size)
    pu = rng.uniform(0, 2 * np.pi, base.n)
    pl = rng.uniform(0, 2 * np.pi, base.k)
    Cr = base.C_reaction
    out = []
    for f in range(count):
        C = C0.copy()
        C.data = C0.data * (1.0 + 0.02 * np.sin(step * f + pc))
        u = u0 * (1.0 + 0.3 * np.sin(step * f + pu))
        lam = lam0 * (1.0 + 0.3 * np.sin(step * f + pl))
        d = C @ (base.strength * u) + Cr @ lam
        out.append(dataclasses.replace(base, C_muscle=C, d=d, label=f"frame {f}"))
    return out


def assert_same_answer(a, b, rel=1e-8):
    scale_f = max(float(np.max(np.abs(b.forces))), 1e-300)
    assert np.max(np.abs(a.forces - b.forces)) <= rel * scale_f
    if b.reactions.size:
        scale_r = max(float(np.max(np.abs(b.reactions))), scale_f * 1e-3)
        assert np.max(np.abs(a.reactions - b.reactions)) <= 10 * rel * scale_r


@pytest.mark.parametrize("unilateral", [None, [0, 2]])
def test_fast_path_matches_full_solve_over_frames(make, unilateral):
    frames = frame_sequence(30, 8, unilateral=unilateral)
    for crit in variants(make):
        fast = Recruiter(crit)
        full = Recruiter(crit, fast_path=False)
        paths = []
        for prob in frames:
            a, b = fast.solve(prob), full.solve(prob)
            check_solution(prob, a, crit)
            assert_same_answer(a, b)
            assert b.path == "interior point" and not b.fallback
            paths.append(a.path)
        assert paths[0] == "interior point"
        if smooth(crit):  # slowly varying frames: the fast path answers
            assert paths.count("warm active set") >= len(frames) - 2, paths
            assert fast.cache_info()["warm_solves"] == paths.count("warm active set")
        else:
            assert set(paths) == {"interior point"} and fast.warm_solves == 0


def test_large_change_gives_the_right_answer_via_fallback(make):
    prob, u0, lam0 = random_problem(31)
    # the next frame loads a different half of the muscles: the idle set changes a lot
    rng = np.random.default_rng(5)
    u1 = np.where(rng.random(prob.n) < 0.5, 0.0, 0.4) + 1e-3
    jump = dataclasses.replace(prob, d=prob.muscle_matrix @ u1 + prob.C_reaction @ (-2.0 * lam0),
                               label="frame 2")
    for crit in variants(make):
        ref = Recruiter(crit, fast_path=False).solve(jump)
        for budget in (40, 1):  # 1 Newton iteration per phase: too few for a nonlinear criterion
            rec = Recruiter(crit, fast_path_iterations=budget)
            rec.solve(prob)
            res = rec.solve(jump)
            check_solution(jump, res, crit)
            assert_same_answer(res, ref)
            if smooth(crit) and budget == 1 and crit.name == "polynomial":
                # one step cannot verify the cubic criterion (a quadratic one may be exact in
                # one step on the free set: then the warm answer stands, verified as any other)
                assert res.fallback and res.path == "interior point" and rec.fallbacks == 1


def test_frame_series_are_deterministic(make):
    frames = frame_sequence(32, 5)
    runs = []
    for _ in range(2):
        rec = Recruiter(make())
        runs.append([rec.solve(p) for p in frames])
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a.forces, b.forces)
        np.testing.assert_array_equal(a.reactions, b.reactions)
        assert a.path == b.path
