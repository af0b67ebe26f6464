"""Compression-only point contacts: their columns in C·f = d and their recruitment (docs/fdk.md §5).

A model's ``<contact name point plane distance>`` is a point on one body against the plane
through the origin of a frame on another body, whose y axis is the outward normal n. Its gap is
g = n·(p − o) (m). The contact can only push: a non-negative reaction λ ≥ 0 (N) that acts with
the force λ·n at the contact point on the point's body and −λ·n at the same point on the plane's
body. Its column in C·f = d is the transposed gap Jacobian (∂g/∂q)ᵀ, so virtual work is
consistent by construction, and it enters the recruitment as a *unilateral* reaction
(`RecruitmentProblem.unilateral`): a free, non-negative variable that costs nothing.

A contact is **active** while g ≤ ``distance``. An inactive contact keeps its column, with every
stored entry an explicit zero, so the compiled CVXPY problem keeps its structure when contacts
open and close; its force is reported as 0.

The solvers `contact`, `fdk` and `fdk-concurrent` (option ``contacts=true``) take these columns
through `recruit_with_contacts`. An active contact whose column lies in the span of the free
reaction columns (joint reactions and FDK supplementary reactions) only competes with those
reactions, which cost nothing either: its force is then indeterminate, and a warning F604 says so.

Reaction names are ``"contact.<name>"``; the forces are in ``FrameSolution.extra["contacts"]``
(name → N) with the gaps (``extra["contact_gaps"]``, m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from spinekit.core.cache import per_model
from spinekit.core.errors import Diagnostic

__all__ = ["ContactColumns", "ContactSet", "contact_set", "contact_columns", "recruit_with_contacts",
           "consistent_equilibrium", "contact_extra", "PREFIX"]

PREFIX = "contact."


@dataclass
class ContactColumns:
    """Contact columns at one posture: ``C`` sparse (6n × c) with a fixed stored pattern (zeros
    for inactive contacts), ``names`` ("contact.<name>"), ``gaps`` (c,) m, ``active`` (c,)
    bool, ``normals`` (c, 3) world, ``points`` (c, 3) world contact points (m)."""

    C: sp.csc_array
    names: tuple[str, ...]
    gaps: np.ndarray
    active: np.ndarray
    normals: np.ndarray
    points: np.ndarray


class ContactSet:
    """The contacts of a model compiled into arrays (built once per model)."""

    def __init__(self, model):
        from spinekit.core.model import GROUND
        from spinekit.core.spatial import rot_zxy

        n = self.n = len(model.bodies)
        idx = {b: i for i, b in enumerate(model.body_names)}
        idx[GROUND] = n
        cs = model.contacts
        self.names = tuple(PREFIX + c.name for c in cs)
        self.ia = np.array([idx[c.point.body] for c in cs], dtype=int)
        self.pa = np.array([c.point.pos for c in cs], dtype=float).reshape(-1, 3)
        self.ib = np.array([idx[c.plane_body] for c in cs], dtype=int)
        ob, nb = [], []
        for c in cs:
            fr = model.frame(c.plane_body, c.plane_frame)
            ob.append(fr.origin)
            nb.append(rot_zxy(fr.orientation)[:, 1])
        self.ob = np.array(ob, dtype=float).reshape(-1, 3)
        self.nb = np.array(nb, dtype=float).reshape(-1, 3)
        self.distance = np.array([c.distance for c in cs], dtype=float)
        c = len(cs)
        rows, cols = [], []
        for j in range(c):
            for body in (self.ia[j], self.ib[j]):
                if body < n:
                    rows.extend(6 * body + np.arange(6))
                    cols.extend([j] * 6)
        # csc pattern: sort by column then row
        order = np.lexsort((np.array(rows, int), np.array(cols, int))) if rows else np.zeros(0, int)
        self._rows = np.array(rows, dtype=np.int64)[order]
        self._cols = np.array(cols, dtype=np.int64)[order]
        self._order = order
        self._indptr = np.searchsorted(self._cols, np.arange(c + 1)).astype(np.int64)

    def evaluate(self, poses) -> ContactColumns:
        """`ContactColumns` (C 6n × c, gaps m, normals, points) at ``poses`` (or a state)."""
        poses = getattr(poses, "poses", poses)
        n = self.n
        c = len(self.names)
        r_ext = np.concatenate([poses.r, np.zeros((1, 3))])
        R_ext = np.concatenate([poses.R, np.eye(3)[None]])
        ra, Ra, rb, Rb = r_ext[self.ia], R_ext[self.ia], r_ext[self.ib], R_ext[self.ib]
        p = ra + np.einsum("cij,cj->ci", Ra, self.pa)
        o = rb + np.einsum("cij,cj->ci", Rb, self.ob)
        nrm = np.einsum("cij,cj->ci", Rb, self.nb)
        gaps = np.einsum("ci,ci->c", nrm, p - o)
        active = gaps <= self.distance
        blocks = []
        for j in range(c):
            on = 1.0 if active[j] else 0.0
            if self.ia[j] < n:
                blocks.append(on * np.concatenate([nrm[j], np.cross(p[j] - ra[j], nrm[j])]))
            if self.ib[j] < n:
                blocks.append(-on * np.concatenate([nrm[j], np.cross(p[j] - rb[j], nrm[j])]))
        data = np.concatenate(blocks)[self._order] if blocks else np.zeros(0)
        C = sp.csc_array((data, self._rows, self._indptr), shape=(6 * n, c))
        return ContactColumns(C, self.names, gaps, active, nrm, p)

    def generalized_forces(self, poses, forces: np.ndarray) -> np.ndarray:
        """Body forces (6n,) of contact forces (c,) N held at their values, at ``poses``: a
        contact open there (gap above its distance) carries nothing, whatever its force."""
        if not len(self.names):
            return np.zeros(6 * self.n)
        cc = self.evaluate(poses)
        return np.asarray(cc.C @ np.where(cc.active, forces, 0.0)).reshape(-1)


def contact_set(model) -> ContactSet:
    """The compiled `ContactSet` of a model (cached while the model is alive)."""
    return per_model(model, "contact_set", lambda: ContactSet(model))


def contact_columns(model, poses) -> ContactColumns:
    """`ContactColumns` of the model's contacts at ``poses`` (Poses or State)."""
    return contact_set(model).evaluate(poses)


def _indeterminate(C_free, Cc: sp.csc_array, active: np.ndarray) -> list[int]:
    """Active contacts whose column lies in the span of the free reaction columns."""
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return []
    B = C_free.toarray() if hasattr(C_free, "toarray") else np.asarray(C_free)
    out = []
    if B.shape[1]:
        Q, Rr = np.linalg.qr(B)
        dg = np.abs(np.diag(Rr))
        keep = dg > 1e-10 * max(float(dg.max(initial=0.0)), 1e-300)
        Q = Q[:, keep]
    else:
        Q = np.zeros((B.shape[0], 0))
    for j in idx:
        col = Cc[:, [j]].toarray().ravel()
        nrm = np.linalg.norm(col)
        if nrm == 0:
            continue
        rest = col - Q @ (Q.T @ col)
        if np.linalg.norm(rest) <= 1e-8 * nrm:
            out.append(int(j))
    return out


def recruit_with_contacts(solver, model, eq, state, frame, criterion, *, C_reaction=None,
                          reaction_names=None, check: bool = True):
    """Recruit with the model's contacts as unilateral reactions beside the reactions of ``eq``
    (or the given ``C_reaction`` / ``reaction_names``, e.g. the linearised FDK columns of the
    concurrent solver). Returns (RecruitmentResult, ContactColumns, diagnostics)."""
    from spinekit.core.recruitment import RecruitmentProblem

    Cr = eq.C_reaction if C_reaction is None else C_reaction
    names = tuple(eq.reaction_names if reaction_names is None else reaction_names)
    cc = contact_columns(model, state)
    k, c = Cr.shape[1], len(cc.names)
    diags: list[Diagnostic] = []
    C = sp.csc_array(sp.hstack([sp.csc_array(Cr), cc.C], format="csc")) if c else Cr
    options = {"label": frame.label, "source": model.source or model.name}
    if getattr(solver, "reserves", False):
        options["reserves"] = "all"
    problem = RecruitmentProblem(C_muscle=eq.C_muscle, d=eq.d, strength=eq.strengths,
                                 muscle_data=eq.muscle_data,
                                 equations=eq.equation_names, muscles=eq.muscle_names,
                                 C_reaction=C, reactions=names + cc.names,
                                 unilateral=np.r_[np.zeros(k, bool), np.ones(c, bool)], **options)
    rec = solver.recruiter(criterion).solve(problem)
    if c:
        rec.reactions[k:][~cc.active] = 0.0  # inactive: zero column, force 0 by definition
        if check and cc.active.any():
            bad = _indeterminate(Cr, cc.C, cc.active)
            if bad:
                where = f"{frame.label}: " if frame.label else ""
                diags.append(Diagnostic(model.source or model.name, 0, "F604",
                                        f"{where}contact force indeterminate: "
                                        f"{', '.join(cc.names[j] for j in bad)} act(s) only in "
                                        "directions that free joint or FDK reactions also take; "
                                        "the split shown is one of many", "warning"))
    return rec, cc, diags


def consistent_equilibrium(eq, problem, kinds: dict | None = None):
    """``eq`` with the reaction columns, names and kinds of the recruitment ``problem``, so that
    ``eq.residual(rec.forces, rec.reactions)`` holds when a solver changed the columns (contacts:
    kind "contact"; ``kinds`` overrides, e.g. the linearised FDK columns of fdk-concurrent)."""
    import dataclasses

    names = tuple(problem.reactions)
    if names == tuple(eq.reaction_names) and not kinds:
        return eq
    old = dict(zip(eq.reaction_names, eq.reaction_kinds))
    over = dict(kinds or {})
    new_kinds = tuple(over.get(nm, old.get(nm, "contact" if nm.startswith(PREFIX) else "other"))
                      for nm in names)
    return dataclasses.replace(eq, C_reaction=sp.csc_matrix(problem.C_reaction), reaction_names=names,
                               reaction_kinds=new_kinds)


def contact_extra(cc: ContactColumns | None, rec, k: int) -> dict:
    """``extra`` entries of a frame: contact forces (N) and gaps (m) by contact name."""
    if cc is None or not len(cc.names):
        return {}
    forces = rec.reactions[k:k + len(cc.names)]
    return {"contacts": {nm[len(PREFIX):]: float(f) for nm, f in zip(cc.names, forces)},
            "contact_gaps": {nm[len(PREFIX):]: float(g) for nm, g in zip(cc.names, cc.gaps)}}
