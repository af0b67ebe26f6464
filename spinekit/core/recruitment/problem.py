"""The recruitment problem of one frame (equations, muscle and reaction columns, bounds,
reserves) and its result; package overview in `spinekit.core.recruitment`. Units: N, N·m."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Mapping, Sequence

import numpy as np
import scipy.sparse as sp

from spinekit.core.errors import Diagnostic


# ---------------------------------------------------------------------------------------------
def _as_matrix(M, shape0: int | None, what: str):
    """Dense 2-D float array or canonical csc_array (sorted, duplicates summed, zeros kept)."""
    if sp.issparse(M):
        M = sp.csc_array(M, dtype=float)
        M.sum_duplicates()
        M.sort_indices()
        if not np.all(np.isfinite(M.data)):
            raise ValueError(f"{what} has non-finite entries")
    else:
        M = np.array(M, dtype=float, ndmin=2, copy=True)
        if M.ndim != 2:
            raise ValueError(f"{what} must be a matrix, got shape {M.shape}")
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{what} has non-finite entries")
    if shape0 is not None and M.shape[0] != shape0:
        raise ValueError(f"{what} has {M.shape[0]} rows, expected {shape0} (one per equation)")
    return M


def _to_csc(M) -> sp.csc_array:
    """Sparse view with the structural pattern (dense arrays: their nonzeros)."""
    if sp.issparse(M):
        return M
    out = sp.csc_array(M)
    out.eliminate_zeros()
    out.sort_indices()
    return out


def _names(given: Sequence[str], count: int, prefix: str, what: str) -> tuple[str, ...]:
    if given is None or len(given) == 0:
        return tuple(f"{prefix}{i}" for i in range(count))
    names = tuple(str(s) for s in given)
    if len(names) != count:
        raise ValueError(f"{len(names)} {what} names for {count} {what}s")
    return names


def _hash_arrays(*arrays) -> str:
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _by_values(cache: dict, B, build, size: int = 4):
    """``build(B)`` for a sparse matrix B, re-used while B's pattern and values repeat (the
    ``size`` most recent entries of ``cache`` are kept)."""
    B = sp.csc_array(B)
    key = (B.shape, _hash_arrays(B.indptr, B.indices, B.data))
    hit = cache.get(key)
    if hit is None:
        hit = cache[key] = build(B)
        while len(cache) > size:
            cache.pop(next(iter(cache)))
    return hit


def _structural(M) -> sp.csr_array:
    """Pattern of the stored entries of M (ones, explicit zeros included) as csr int8."""
    P = sp.csr_array(M, copy=True)
    P.data = np.ones(P.data.shape, dtype=np.int8)
    return P


def _pattern_key(M: sp.csc_array) -> tuple:
    return (M.shape, _hash_arrays(M.indptr.astype(np.int64), M.indices.astype(np.int64)))


def _scale_columns(M: sp.csc_array, scale: np.ndarray) -> sp.csc_array:
    """M · diag(scale) keeping every stored entry (scipy's matmul drops computed zeros)."""
    out = sp.csc_array(M, dtype=float, copy=True)
    out.data = out.data * np.repeat(np.asarray(scale, float), np.diff(out.indptr))
    return out


@dataclass(frozen=True, eq=False)
class RecruitmentProblem:
    """The recruitment problem of one frame (see the module docstring for the equations).

    Attributes (m equations, n muscles, k reactions, r reserves):

    - ``C_muscle`` (m, n): force or moment in each equation per newton of muscle tension
      (dimensionless or m); dense array or scipy.sparse.
    - ``d`` (m,): known side, N or N·m.
    - ``strength`` (n,): muscle strengths N_i > 0, N.
    - ``equations`` (m,), ``muscles`` (n,), ``reactions`` (k,): names (defaults ``eq0`` …).
    - ``C_reaction`` (m, k): reaction columns (free unless flagged ``unilateral``).
    - ``unilateral``: which reaction columns are ``≥ 0`` — k bools, indices or names.
    - ``reserves``: equation names (or ``"all"``) that get a reserve actuator each; ``C_reserve``
      (m, r2) with ``reserve_names`` adds reserve columns of your own (e.g. a driven DOF's
      Jacobian column). ``reserve_strength`` (scalar or (r,)) scales their activation a = r/R0
      (N or N·m); the cost is ``reserve_penalty · Σ|a|`` (see ``Criterion.reserve_cost``).
    - ``muscle_data``: per-muscle arrays (n,) for weighted criteria, e.g. ``{"volume": V}`` m³.
    - ``label``: where this frame is, for messages (``"frame 3 (t = 0.20 s)"``); ``source``: the
      file name used in diagnostics.
    """

    C_muscle: Any
    d: Any
    strength: Any
    equations: Sequence[str] = ()
    muscles: Sequence[str] = ()
    C_reaction: Any = None
    reactions: Sequence[str] = ()
    unilateral: Any = None
    reserves: Any = ()
    C_reserve: Any = None
    reserve_names: Sequence[str] = ()
    reserve_strength: Any = 1.0
    muscle_data: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""
    source: str = "<recruitment>"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        Cm = _as_matrix(self.C_muscle, None, "C_muscle")
        m, n = Cm.shape
        set_(self, "C_muscle", Cm)
        d = np.asarray(self.d, dtype=float).reshape(-1)
        if d.shape != (m,) or not np.all(np.isfinite(d)):
            raise ValueError(f"d must be {m} finite numbers, got shape {np.shape(self.d)}")
        set_(self, "d", d)
        N = np.asarray(self.strength, dtype=float).reshape(-1)
        if N.shape != (n,) or not np.all(np.isfinite(N)) or np.any(N <= 0):
            raise ValueError(f"strength must be {n} finite positive numbers (N)")
        set_(self, "strength", N)
        set_(self, "equations", _names(self.equations, m, "eq", "equation"))
        set_(self, "muscles", _names(self.muscles, n, "muscle", "muscle"))
        Cr = sp.csc_array((m, 0)) if self.C_reaction is None else _as_matrix(self.C_reaction, m, "C_reaction")
        set_(self, "C_reaction", Cr)
        k = Cr.shape[1]
        set_(self, "reactions", _names(self.reactions, k, "reaction", "reaction"))
        set_(self, "unilateral", self._mask(self.unilateral, k))
        # reserves
        if isinstance(self.reserves, str):
            res = tuple(self.equations) if self.reserves == "all" else (self.reserves,)
        else:
            res = tuple(str(s) for s in (self.reserves or ()))
        index = {e: i for i, e in enumerate(self.equations)}
        unknown = [r for r in res if r not in index]
        if unknown:
            raise ValueError(f"reserves name unknown equations: {', '.join(unknown)}")
        set_(self, "reserves", res)
        if self.C_reserve is not None:
            Cx = _as_matrix(self.C_reserve, m, "C_reserve")
            set_(self, "C_reserve", Cx)
            set_(self, "reserve_names", _names(self.reserve_names, Cx.shape[1], "reserve", "reserve"))
        else:
            set_(self, "reserve_names", ())
        r = len(res) + len(self.reserve_names)
        R0 = np.broadcast_to(np.asarray(self.reserve_strength, dtype=float), (r,)).copy()
        if r and (not np.all(np.isfinite(R0)) or np.any(R0 <= 0)):
            raise ValueError("reserve_strength must be positive")
        set_(self, "reserve_strength", R0)
        data = {}
        for key, val in dict(self.muscle_data).items():
            arr = np.asarray(val, dtype=float).reshape(-1)
            if arr.shape != (n,):
                raise ValueError(f"muscle_data['{key}'] must have {n} entries")
            data[str(key)] = arr
        set_(self, "muscle_data", data)

    @classmethod
    def from_equilibrium(cls, eq, **options) -> "RecruitmentProblem":
        """From a ``spinekit.core.dynamics.Equilibrium`` (or anything with ``C_muscle``,
        ``C_reaction``, ``d``, ``strengths``, ``muscle_names``, ``reaction_names``,
        ``equation_names``, optionally ``muscle_data``): every reaction column is free unless
        ``unilateral=`` says otherwise; other keyword options (``reserves``, ``label``,
        ``muscle_data`` …) pass on."""
        options.setdefault("muscle_data", getattr(eq, "muscle_data", None) or {})
        if getattr(eq, "source", ""):  # an Equilibrium of `assemble`: R5xx name the model file
            options.setdefault("source", eq.source)
        return cls(C_muscle=eq.C_muscle, d=eq.d, strength=eq.strengths,
                   equations=eq.equation_names, muscles=eq.muscle_names,
                   C_reaction=eq.C_reaction, reactions=eq.reaction_names, **options)

    def _mask(self, given, k: int) -> np.ndarray:
        if given is None:
            return np.zeros(k, dtype=bool)
        items = list(given) if not isinstance(given, np.ndarray) else list(given.ravel())
        if items and all(isinstance(x, (bool, np.bool_)) for x in items):
            if len(items) != k:  # not indices 0 and 1: a mask of the wrong length
                raise ValueError(f"unilateral has {len(items)} flags for {k} reaction columns")
            return np.array(items, dtype=bool)
        mask = np.zeros(k, dtype=bool)
        names = {nm: i for i, nm in enumerate(self.reactions)}
        for x in items:
            if isinstance(x, str):
                if x not in names:
                    raise ValueError(f"unilateral names unknown reaction '{x}'")
                mask[names[x]] = True
            elif isinstance(x, (int, np.integer)) and 0 <= x < k:
                mask[int(x)] = True
            else:
                raise ValueError(f"unilateral: {x!r} is not a reaction name or a column index "
                                 f"0 … {k - 1}")
        return mask

    # -- sizes and derived matrices --------------------------------------------------------
    @property
    def m(self) -> int:
        """Number of equations."""
        return self.C_muscle.shape[0]

    @property
    def n(self) -> int:
        """Number of muscles."""
        return self.C_muscle.shape[1]

    @property
    def k(self) -> int:
        """Number of reaction columns."""
        return self.C_reaction.shape[1]

    @property
    def n_reserves(self) -> int:
        return len(self.reserves) + len(self.reserve_names)

    @property
    def reserve_labels(self) -> tuple[str, ...]:
        """Names of the reserve actuators: ``reserve:<equation>`` then ``reserve_names``."""
        return tuple(f"reserve:{e}" for e in self.reserves) + tuple(self.reserve_names)

    @cached_property
    def muscle_matrix(self) -> sp.csc_array:
        """C_muscle · diag(N) (m, n): equation terms per unit activation (N or N·m); same stored
        pattern as ``C_muscle``."""
        return _scale_columns(_to_csc(self.C_muscle), self.strength)

    @cached_property
    def reserve_matrix(self) -> sp.csc_array:
        """(m, r) reserve columns scaled by their strength: terms per unit reserve activation."""
        m = self.m
        if not self.reserves and self.C_reserve is None:
            return sp.csc_array((m, 0))
        idx = {e: i for i, e in enumerate(self.equations)}
        unit = sp.csc_array((np.ones(len(self.reserves)),
                             (np.array([idx[e] for e in self.reserves], dtype=np.int64),
                              np.arange(len(self.reserves)))),
                            shape=(m, len(self.reserves)))
        R = unit
        if self.C_reserve is not None:
            R = sp.csc_array(sp.hstack([unit, _to_csc(self.C_reserve)], format="csc"))
        return _scale_columns(R, self.reserve_strength)

    @cached_property
    def system_matrix(self) -> sp.csc_array:
        """[C_muscle·diag(N) | C_unilateral | R·R0 | C_free] (m, n + k + r): the columns of all
        unknowns x = [u; λ_unilateral; reserve activations; λ_free]."""
        Cr = _to_csc(self.C_reaction)
        return sp.csc_array(sp.hstack([self.muscle_matrix, Cr[:, np.flatnonzero(self.unilateral)],
                                       self.reserve_matrix,
                                       Cr[:, np.flatnonzero(~self.unilateral)]], format="csc"))

    def structure_key(self) -> tuple:
        """Hashable key of everything that decides the compiled problem's structure."""
        return (self.m, self.n, self.k,
                _pattern_key(_to_csc(self.C_muscle)),
                _pattern_key(_to_csc(self.C_reaction)),
                _hash_arrays(self.unilateral),
                _pattern_key(self.reserve_matrix))

    def residual(self, forces, reactions=None, reserves=None) -> np.ndarray:
        """d − C_muscle·f − C_reaction·λ − R·r per equation (m,), N or N·m."""
        res = self.d - _to_csc(self.C_muscle) @ np.asarray(forces, float)
        if self.k and reactions is not None:
            res = res - _to_csc(self.C_reaction) @ np.asarray(reactions, float)
        if self.n_reserves and reserves is not None:
            res = res - self.reserve_matrix @ (np.asarray(reserves, float) / self.reserve_strength)
        return res


# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RecruitmentResult:
    """Solution of one frame.

    ``forces`` (n,) N and ``activations`` (n,) = f/N in the order of ``problem.muscles``;
    ``reactions`` (k,) N or N·m in the order of ``problem.reactions``; ``reserves`` (r,) in the
    order of ``problem.reserve_labels``; ``residual`` (m,) d − C·x per equation after
    refinement; ``objective`` the value of each (lexicographic) stage; ``iterations`` and
    ``solve_time`` (s, as reported by the solver) summed over stages, ``wall_time`` (s) of the
    whole call; ``compiled`` True when this call built the CVXPY problem; ``diagnostics``
    holds warnings (reserves carrying load, indeterminate reactions, non-DPP criterion).
    """

    problem: RecruitmentProblem
    forces: np.ndarray
    activations: np.ndarray
    reactions: np.ndarray
    reserves: np.ndarray
    residual: np.ndarray
    objective: tuple[float, ...]
    status: str
    solver: str
    criterion: str
    iterations: int
    solve_time: float
    wall_time: float
    compiled: bool
    diagnostics: tuple[Diagnostic, ...] = ()
    #: which path answered: ``"interior point"`` (the compiled CVXPY problem, then polish and
    #: refinement) or ``"warm active set"`` (the fast path from the previous solve of this
    #: structure, KKT-verified); a repeated identical problem reports its original path
    path: str = "interior point"
    #: True when the fast path was tried, did not verify, and the interior point answered
    fallback: bool = False

    @property
    def max_residual(self) -> float:
        """Largest |residual| over the equations (N or N·m)."""
        return float(np.max(np.abs(self.residual))) if self.residual.size else 0.0

    def muscle_forces(self) -> dict[str, float]:
        """``{muscle name: force in N}``."""
        return dict(zip(self.problem.muscles, map(float, self.forces)))

    def reaction_forces(self) -> dict[str, float]:
        """``{reaction name: value in N or N·m}``."""
        return dict(zip(self.problem.reactions, map(float, self.reactions)))


def _worst(problem: RecruitmentProblem, residual: np.ndarray, tol: float, count: int = 5) -> str:
    """``"'L4L5.Mz' 12.3, 'L4L5.Mx' -4.1 (N or N·m)"`` — the largest residuals by name."""
    r = np.asarray(residual, float)
    if r.size == 0:
        return "no equations"
    order = np.argsort(-np.abs(r), kind="stable")
    big = [i for i in order if abs(r[i]) > tol][:count] or list(order[:1])
    more = int(np.sum(np.abs(r) > tol)) - len(big)
    txt = ", ".join(f"'{problem.equations[i]}' residual {r[i]:.4g}" for i in big)
    if more > 0:
        txt += f" and {more} more"
    return txt + " (N or N·m)"


def _dense(M) -> np.ndarray:
    return M.toarray() if sp.issparse(M) else np.asarray(M, float)

