"""OpenSim exporter (issue 11): a spinekit Model → an OpenSim 4 model file (``.osim``, format 40000).

The mapping (tables in docs/opensim.md):

- every body → ``Body`` with mass, ``mass_center`` and ``inertia`` (OpenSim also takes the
  inertia about the COM in body axes as ``Ixx Iyy Izz Ixy Ixz Iyz`` tensor entries: copied as is);
  its frames → ``PhysicalOffsetFrame`` components of the body (same names), its points →
  ``Marker``\\ s named ``BODY_POINT``; ground frames and points likewise on ``Ground``;
- every tree joint → an OpenSim joint whose parent and child frames ARE the spinekit joint
  frames, so the OpenSim coordinates equal spinekit's measures (m, rad):

  ========== ===================================================================
  weld       ``WeldJoint``
  revolute   ``PinJoint`` (rotation about the common z axis = spinekit's rz)
  prismatic  ``SliderJoint`` (translation along the common x axis = tx)
  universal, spherical, six-dof
             ``CustomJoint``: rotation1..3 about z, x, y (coordinates ``J_rz``,
             ``J_rx``, ``J_ry``), translation1..3 along x, y, z (``J_tx`` …);
             constrained measures get a ``Constant`` 0 function
  ========== ===================================================================

  OpenSim's SpatialTransform composes the rotations body-fixed (R = R1·R2·R3, each about its
  axis) and applies the translations along axes of the *parent* joint frame — so
  ``X_PC = (Rz(rz)·Rx(rx)·Ry(ry), [tx, ty, tz])`` is exactly spinekit's "translation in the
  parent joint frame, then Z-X-Y rotation" (checked against OpenSim in tests/test_osim.py).
  Coordinates are unlocked, with ``range`` = the measure's lower/upper limits (±π rad or ±1 m
  when absent) and ``default_value`` = the measure in the neutral posture;
- muscles → ``Millard2012EquilibriumMuscle`` (or ``DeGrooteFregly2016Muscle``) with a rigid
  tendon, the same path points and ``max_isometric_force`` = strength, no activation floor
  (``min_control`` and Millard's ``minimum_activation`` 0); fibre parameters are chosen so that
  the fibres are at optimal length in the neutral posture;
- bushings → ``BushingForce`` (linear symmetric laws, rest 0) or ``ExpressionBasedBushingForce``
  (asymmetric, offset or polynomial laws), between frames rotated by ``B`` (below) so that
  OpenSim's X-Y-Z deflection angles equal spinekit's Z-X-Y measures: exact, not a
  small-angle approximation; springs → ``PointToPointSpring`` (``PathSpring`` when tension-only);
  torsional springs → ``SpringGeneralizedForce`` on the measure's coordinate; loads →
  ``PrescribedForce`` with constant functions; gravity → ``gravity``.

Loops: OpenSim joints form a tree. A model with loop-closing joints is refused (E811, naming
them) unless ``loops="constraints"``: then a weld loop joint becomes a ``WeldConstraint``, a
spherical one a ``PointConstraint``, a six-dof one is left out (it constrains nothing; its
bushings stay), and any other type is E812.

Dropped (warnings W83x): measure roles and drivers (W831); discs, hand-load rule, task
variables, the reference subject and muscle volumes (W832); contacts (W837: OpenSim's contact
forces are compliant, not compression-only reactions). Joint ``weight`` is spent on choosing the
tree; muscle path points' ``via`` flag is their place in the path (the importer restores it).
This module never imports the ``opensim`` package.
"""

from __future__ import annotations

import math
import os

import numpy as np
from lxml import etree

from spinekit.core.errors import Collector, Diagnostic, SpinekitError
from spinekit.core.model import GROUND, JOINT_CONSTRAINS, MEASURES, ROTATIONS, Model
from spinekit.core.protocols import Exporter
from spinekit.core.spatial import rot_zxy, rotx, roty, rotz, zxy_from_matrix

#: OpenSimDocument Version written
FORMAT_VERSION = "40000"
#: muscle models the exporter can write
MUSCLE_MODELS = {"millard": "Millard2012EquilibriumMuscle", "degroote": "DeGrooteFregly2016Muscle"}
#: loop handling
LOOP_MODES = ("refuse", "constraints")
#: coordinate range used when a measure has no limit (rad / m)
DEFAULT_RANGE = {"rot": (-math.pi, math.pi), "trans": (-1.0, 1.0)}
#: fraction of the neutral path length given to the (rigid) tendon
TENDON_FRACTION = 0.2
#: a constrained measure further from zero than this in the neutral posture (m or rad) is W833
W833_OFFSET = 1e-6

#: CustomJoint transform axes in spinekit's measure order: (OpenSim axis name, measure, axis)
CUSTOM_AXES = (("rotation1", "rz", (0.0, 0.0, 1.0)), ("rotation2", "rx", (1.0, 0.0, 0.0)),
               ("rotation3", "ry", (0.0, 1.0, 0.0)), ("translation1", "tx", (1.0, 0.0, 0.0)),
               ("translation2", "ty", (0.0, 1.0, 0.0)), ("translation3", "tz", (0.0, 0.0, 1.0)))

#: ``B`` maps spinekit joint-frame axes to bushing-frame axes: bushing frame = joint frame · B with
#: B·e_x = e_z, B·e_y = e_x, B·e_z = e_y, so that Bᵀ·Rz(a)Rx(b)Ry(c)·B = Rx(a)Ry(b)Rz(c):
#: OpenSim's (x, y, z) bushing deflections are spinekit's (rz, rx, ry) and (tz, tx, ty).
BUSHING_B = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
#: OpenSim bushing direction → spinekit measure
BUSHING_ROT = {"x": "rz", "y": "rx", "z": "ry"}
BUSHING_TRANS = {"x": "tz", "y": "tx", "z": "ty"}


# ----------------------------------------------------------------------------- rotations

def rot_xyz(angles) -> np.ndarray:
    """OpenSim's frame orientation: body-fixed X-Y-Z angles (rad) → Rx(a)·Ry(b)·Rz(c)."""
    a, b, c = angles
    return rotx(a) @ roty(b) @ rotz(c)


def xyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Body-fixed X-Y-Z angles (rad) of a rotation matrix (inverse of `rot_xyz`; at gimbal
    lock, |b| = π/2, the third angle is set to 0)."""
    s = max(-1.0, min(1.0, float(R[0, 2])))
    b = math.asin(s)
    if abs(s) > 1.0 - 1e-12:
        return np.array([math.atan2(R[2, 1], R[1, 1]), b, 0.0])
    return np.array([math.atan2(-R[1, 2], R[2, 2]), b, math.atan2(-R[0, 1], R[0, 0])])


def fmt(v: float) -> str:
    """Shortest text that reads back as the same float."""
    v = float(v)
    if v == 0.0:
        return "0"
    r = repr(v)
    return r[:-2] if r.endswith(".0") else r


def vec(vals) -> str:
    return " ".join(fmt(x) for x in vals)


def body_path(body: str, frame: str = "") -> str:
    """OpenSim component path of a spinekit body (or one of its frames)."""
    base = "/ground" if body == GROUND else f"/bodyset/{body}"
    return f"{base}/{frame}" if frame else base


def coordinate_name(joint: str, measure: str) -> str:
    """Name of the OpenSim coordinate that carries ``measure`` of ``joint``."""
    return f"{joint}_{measure}"


def marker_name(body: str, point: str) -> str:
    return f"{body}_{point}"


def path_point_name(muscle: str, k: int, point: str = "") -> str:
    """OpenSim name of the k-th path point (from 1): ``MUSCLE-Pk``, or ``MUSCLE-Pk-POINT`` when
    it is the named body point POINT (the importer then restores the reference)."""
    return f"{muscle}-P{k}-{point}" if point else f"{muscle}-P{k}"


# ----------------------------------------------------------------------------- neutral measures

def neutral_measures(model: Model) -> dict[str, np.ndarray]:
    """Six measures (m, rad) of every joint in the neutral posture."""
    from spinekit.core.posture import neutral_poses

    return measures_at(model, neutral_poses(model))


def measures_at(model: Model, poses) -> dict[str, np.ndarray]:
    """Six measures (tx, ty, tz, rz, rx, ry; m, rad) of every joint for body poses ``poses``."""
    from spinekit.core.posture import frame_pose

    out = {}
    for j in model.joints:
        rP, RP = frame_pose(model, poses, j.parent, j.parent_frame)
        rC, RC = frame_pose(model, poses, j.child, j.child_frame)
        t = RP.T @ (rC - rP)
        out[j.name] = np.concatenate([t, zxy_from_matrix(RP.T @ RC)])
    return out


def _law_expression(law, var: str) -> str:
    """Lepton expression of the restoring generalized force of a spinekit law on OpenSim
    deflection ``var``; OpenSim applies minus the expression (see docs/opensim.md)."""
    if law.rest == 0.0:
        d = var
    elif law.rest > 0:
        d = f"({var}-{fmt(law.rest)})"
    else:
        d = f"({var}+{fmt(-law.rest)})"
    kn = law.stiffness if law.stiffness_negative is None else law.stiffness_negative
    terms = []
    if kn == law.stiffness:
        terms.append(f"{fmt(law.stiffness)}*{d}")
    else:
        terms.append(f"{fmt(law.stiffness)}*{d}*step({d})")
        terms.append(f"{fmt(kn)}*{d}*(1-step({d}))")
    for i, c in enumerate(law.poly):
        if c:
            terms.append(f"{fmt(c)}*{d}*abs({d})^{i + 1}")
    return " + ".join(terms)


# ----------------------------------------------------------------------------- the exporter

class _Writer:
    def __init__(self, model: Model, muscle: str, loops: str, col: Collector, defaults=None, locked=()):
        self.model, self.muscle, self.loops, self.col = model, muscle, loops, col
        self.defaults, self.locked = defaults, set(locked)
        self.E = etree.Element
        self.taken: dict[str, set] = {}

    def unique(self, space: str, name: str, line: int, what: str) -> str:
        """``name``, made unique within an OpenSim set (forces, markers, constraints share one
        namespace each in OpenSim, not in spinekit)."""
        taken = self.taken.setdefault(space, set())
        out, k = name, 2
        while out in taken:
            out = f"{name}_{k}"
            k += 1
        if out != name:
            self.col.add(line, "W836", f"{what} '{name}' shares its name with another element of OpenSim's "
                         f"{space}: written as '{out}'", "warning")
        taken.add(out)
        return out

    @staticmethod
    def sub(parent, tag, text=None, **attrs):
        el = etree.SubElement(parent, tag, **attrs)
        if text is not None:
            el.text = text
        return el

    def offset_frame(self, parent, name, socket_parent, origin, R):
        f = self.sub(parent, "PhysicalOffsetFrame", name=name)
        self.sub(f, "socket_parent", socket_parent)
        self.sub(f, "translation", vec(origin))
        self.sub(f, "orientation", vec(xyz_from_matrix(R)))
        return f

    def frame_components(self, parent, frames):
        if not frames:
            return
        comps = self.sub(parent, "components")
        for fr in frames:
            self.offset_frame(comps, fr.name, "..", fr.origin, rot_zxy(fr.orientation))

    def write(self) -> etree._Element:
        from spinekit.core.topology import spanning_tree

        model, sub = self.model, self.sub
        tree = spanning_tree(model)
        self.tree = tree
        self.check_loops(tree)
        self.neutral = neutral_measures(model)
        if self.defaults:
            self.neutral.update({k: np.asarray(v, float) for k, v in self.defaults.items()})
        doc = self.E("OpenSimDocument", Version=FORMAT_VERSION)
        m = sub(doc, "Model", name=model.name)
        ground = sub(m, "Ground", name="ground")
        self.frame_components(ground, model.ground.frames)
        sub(m, "gravity", vec(model.gravity))
        credits = f"Exported by spinekit from {os.path.basename(model.source) or model.name}."
        if model.description:
            credits += " " + model.description
        sub(m, "credits", credits)
        sub(m, "publications", "")
        sub(m, "length_units", "meters")
        sub(m, "force_units", "N")
        bodyset_el = sub(m, "BodySet", name="bodyset")
        bodyset = sub(bodyset_el, "objects")
        for b in model.bodies:
            be = sub(bodyset, "Body", name=b.name)
            self.frame_components(be, b.frames)
            sub(be, "mass", fmt(b.mass))
            sub(be, "mass_center", vec(b.com))
            sub(be, "inertia", vec(b.inertia))
        self.object_groups(bodyset_el, [(b.name, b.group) for b in model.bodies])
        jointset = sub(sub(m, "JointSet", name="jointset"), "objects")
        for j in model.joints:
            if j.name in tree.loop_joints:
                continue
            self.joint(jointset, j)
        cset = sub(sub(m, "ConstraintSet", name="constraintset"), "objects")
        for name in tree.loop_joints:
            self.loop_constraint(cset, model.joint(name))
        forceset_el = sub(m, "ForceSet", name="forceset")
        forces = sub(forceset_el, "objects")
        written = [(self.muscle_element(forces, mu), mu.group) for mu in model.muscles]
        for bu in model.bushings:
            self.bushing(forces, bu)
        for s in model.springs:
            self.spring(forces, s)
        for t in model.torsional_springs:
            self.torsional(forces, t)
        for ld in model.loads:
            self.load(forces, ld)
        self.object_groups(forceset_el, written)
        markers = sub(sub(m, "MarkerSet", name="markerset"), "objects")
        for owner, points in [(GROUND, model.ground.points)] + [(b.name, b.points) for b in model.bodies]:
            for p in points:
                mk = sub(markers, "Marker", name=self.unique("markerset", marker_name(owner, p.name), p.line, "point"))
                sub(mk, "socket_parent_frame", body_path(owner))
                sub(mk, "location", vec(p.pos))
                sub(mk, "fixed", "true")
        self.dropped()
        return doc

    def object_groups(self, set_el, members) -> None:
        """The spinekit ``group`` of bodies or muscles as OpenSim ObjectGroups of a Set
        (``members``: (OpenSim name, group) pairs; no group, no ObjectGroup)."""
        by_group: dict[str, list[str]] = {}
        for name, group in members:
            if group:
                by_group.setdefault(group, []).append(name)
        if not by_group:
            return
        groups = self.sub(set_el, "groups")
        for group, names in by_group.items():
            self.sub(self.sub(groups, "ObjectGroup", name=group), "members", " ".join(names))

    # -- loops
    def check_loops(self, tree) -> None:
        model = self.model
        if not tree.loop_joints:
            return
        loops = [model.joint(n) for n in tree.loop_joints]
        if self.loops == "refuse":
            names = ", ".join(f"{j.name} ({j.type})" for j in loops)
            raise SpinekitError(Diagnostic(self.col.file, loops[0].line, "E811",
                                           f"the model has {len(loops)} closed loop(s): OpenSim joints form a tree; "
                                           f"loop-closing joints: {names}. Export with --loops constraints (spinekit to-osim; "
                                           "spinekit export: --exporter osim:loops=constraints; Python: loops=\"constraints\") "
                                           "(weld → WeldConstraint, spherical → PointConstraint, six-dof left out) "
                                           "or open the loops"))
        bad = [j for j in loops if j.type not in ("weld", "spherical", "six-dof")]
        if bad:
            raise SpinekitError([Diagnostic(self.col.file, j.line, "E812",
                                            f"loop-closing joint '{j.name}' is {j.type}: OpenSim has no constraint "
                                            "for it (only weld → WeldConstraint, spherical → PointConstraint, "
                                            "six-dof → left out)") for j in bad])

    def loop_constraint(self, cset, j) -> None:
        sub = self.sub
        if j.type == "six-dof":
            self.col.add(j.line, "W835", f"loop-closing joint '{j.name}' is six-dof: it constrains nothing and is "
                         "left out (elastic elements on it are exported between its frames)", "warning")
            return
        if j.type == "weld":
            c = sub(cset, "WeldConstraint", name=self.unique("constraintset", j.name, j.line, "joint"))
            sub(c, "socket_frame1", body_path(j.parent, j.parent_frame))
            sub(c, "socket_frame2", body_path(j.child, j.child_frame))
            return
        c = sub(cset, "PointConstraint", name=self.unique("constraintset", j.name, j.line, "joint"))
        for k, (b, f) in enumerate(((j.parent, j.parent_frame), (j.child, j.child_frame)), start=1):
            sub(c, f"socket_body_{k}", body_path(b))
            sub(c, f"location_body_{k}", vec(self.model.frame(b, f).origin))

    # -- joints
    def coordinate(self, parent, j, measure: str) -> None:
        spec = j.measure_map[measure]
        kind = "rot" if measure in ROTATIONS else "trans"
        default = float(self.neutral[j.name][MEASURES.index(measure)])
        lo = spec.lower if spec.lower is not None else DEFAULT_RANGE[kind][0]
        hi = spec.upper if spec.upper is not None else DEFAULT_RANGE[kind][1]
        lo, hi = min(lo, default), max(hi, default)
        c = self.sub(parent, "Coordinate", name=coordinate_name(j.name, measure))
        self.sub(c, "default_value", fmt(default))
        self.sub(c, "default_speed_value", "0")
        self.sub(c, "range", vec((lo, hi)))
        self.sub(c, "clamped", "false")
        self.sub(c, "locked", "true" if (j.name, measure) in self.locked else "false")

    def joint(self, parent, j) -> None:
        sub = self.sub
        tag = {"weld": "WeldJoint", "revolute": "PinJoint", "prismatic": "SliderJoint"}.get(j.type, "CustomJoint")
        je = sub(parent, tag, name=j.name)
        sub(je, "socket_parent_frame", body_path(j.parent, j.parent_frame))
        sub(je, "socket_child_frame", body_path(j.child, j.child_frame))
        constrained = set(JOINT_CONSTRAINS[j.type])
        nv = self.neutral[j.name]
        # below a micrometre (a microradian) the default pose is OpenSim's to round-off: not said
        off = [(m, v) for m, v in zip(MEASURES, nv) if m in constrained and abs(v) > W833_OFFSET]
        if off:
            sizes = ", ".join(f"{m} {v * 1e3:.3g} mm" if m.startswith("t") else f"{m} {math.degrees(v):.3g}°"
                              for m, v in off)
            self.col.add(j.line, "W833", f"joint '{j.name}' ({j.type}): in the neutral posture its constrained "
                         f"measure(s) {', '.join(m for m, _ in off)} are not zero ({sizes}), which OpenSim's "
                         "default pose cannot reproduce (bodies follow the joint)", "warning")
        if tag == "WeldJoint":
            return
        coords = sub(je, "coordinates")
        free = [m for _, m, _ in CUSTOM_AXES if m not in constrained]
        for m in free:
            self.coordinate(coords, j, m)
        if tag != "CustomJoint":
            return
        st = sub(je, "SpatialTransform")
        for axname, m, axis in CUSTOM_AXES:
            ta = sub(st, "TransformAxis", name=axname)
            if m in constrained:
                sub(ta, "coordinates", "")
                sub(ta, "axis", vec(axis))
                sub(sub(ta, "Constant", name="function"), "value", "0")
            else:
                sub(ta, "coordinates", coordinate_name(j.name, m))
                sub(ta, "axis", vec(axis))
                sub(sub(ta, "LinearFunction", name="function"), "coefficients", "1 0")

    # -- forces
    def _world(self, pp, poses):
        r, R = poses.pose(pp.body)
        return r + R @ np.asarray(pp.pos, float)

    def muscle_element(self, parent, mu) -> str:
        """Write one muscle; returns its OpenSim name."""
        from spinekit.core.posture import neutral_poses

        if not hasattr(self, "_poses"):
            self._poses = neutral_poses(self.model)
        sub = self.sub
        me = sub(parent, MUSCLE_MODELS[self.muscle], name=self.unique("forceset", mu.name, mu.line, "muscle"))
        gp = sub(me, "GeometryPath", name="path")
        objs = sub(sub(gp, "PathPointSet"), "objects")
        pts = [self._world(p, self._poses) for p in mu.path]
        length = float(sum(np.linalg.norm(b - a) for a, b in zip(pts, pts[1:])))
        for i, p in enumerate(mu.path, start=1):
            pe = sub(objs, "PathPoint", name=path_point_name(mu.name, i, p.name))
            sub(pe, "socket_parent_frame", body_path(p.body))
            sub(pe, "location", vec(p.pos))
        sub(me, "max_isometric_force", fmt(mu.strength))
        sub(me, "optimal_fiber_length", fmt((1.0 - TENDON_FRACTION) * length))
        sub(me, "tendon_slack_length", fmt(TENDON_FRACTION * length))
        sub(me, "pennation_angle_at_optimal", "0")
        sub(me, "ignore_tendon_compliance", "true")
        sub(me, "min_control", "0")
        if self.muscle == "millard":
            sub(me, "ignore_activation_dynamics", "true")
            sub(me, "minimum_activation", "0")  # spinekit muscles have no activation floor
        else:
            sub(me, "ignore_passive_fiber_force", "true")
        return me.get("name")

    def _two_frames(self, el, a, b) -> None:
        """socket_frame1/2 of a bushing on frames ``a`` and ``b`` ((body, frame) pairs), through
        offset frames rotated by BUSHING_B."""
        self.sub(el, "socket_frame1", "frame1")
        self.sub(el, "socket_frame2", "frame2")
        frames = self.sub(el, "frames")
        for name, (body, frame) in (("frame1", a), ("frame2", b)):
            self.offset_frame(frames, name, body_path(body, frame), (0.0, 0.0, 0.0), BUSHING_B)

    def bushing(self, parent, bu) -> None:
        sub = self.sub
        if bu.joint:
            j = self.model.joint(bu.joint)
            a, b = (j.parent, j.parent_frame), (j.child, j.child_frame)
        else:
            a, b = (bu.parent, bu.parent_frame), (bu.child, bu.child_frame)
        laws = {law.measure: law for law in bu.laws}
        linear = all(law.rest == 0.0 and not any(law.poly) and law.stiffness_negative in (None, law.stiffness)
                     for law in bu.laws)
        if linear:
            el = sub(parent, "BushingForce", name=self.unique("forceset", bu.name, bu.line, "bushing"))
            self._two_frames(el, a, b)
            rot = [laws[BUSHING_ROT[x]].stiffness if BUSHING_ROT[x] in laws else 0.0 for x in "xyz"]
            tra = [laws[BUSHING_TRANS[x]].stiffness if BUSHING_TRANS[x] in laws else 0.0 for x in "xyz"]
            sub(el, "rotational_stiffness", vec(rot))
            sub(el, "translational_stiffness", vec(tra))
            sub(el, "rotational_damping", "0 0 0")
            sub(el, "translational_damping", "0 0 0")
            return
        el = sub(parent, "ExpressionBasedBushingForce", name=self.unique("forceset", bu.name, bu.line, "bushing"))
        self._two_frames(el, a, b)
        for x in "xyz":
            for prefix, var, table in (("M", "theta", BUSHING_ROT), ("F", "delta", BUSHING_TRANS)):
                law = laws.get(table[x])
                sub(el, f"{prefix}{x}_expression", "0" if law is None else _law_expression(law, f"{var}_{x}"))
        sub(el, "rotational_damping", "0 0 0")
        sub(el, "translational_damping", "0 0 0")

    def spring(self, parent, s) -> None:
        from spinekit.core.posture import neutral_poses

        sub = self.sub
        rest = s.rest_length
        if rest is None:
            poses = neutral_poses(self.model)
            rest = float(np.linalg.norm(self._world(s.b, poses) - self._world(s.a, poses)))
        if s.tension_only:
            el = sub(parent, "PathSpring", name=self.unique("forceset", s.name, s.line, "spring"))
            objs = sub(sub(sub(el, "GeometryPath", name="path"), "PathPointSet"), "objects")
            for i, p in enumerate((s.a, s.b), start=1):
                pe = sub(objs, "PathPoint", name=f"{s.name}-P{i}")
                sub(pe, "socket_parent_frame", body_path(p.body))
                sub(pe, "location", vec(p.pos))
            sub(el, "resting_length", fmt(rest))
            sub(el, "stiffness", fmt(s.stiffness))
            sub(el, "dissipation", "0")
            return
        el = sub(parent, "PointToPointSpring", name=self.unique("forceset", s.name, s.line, "spring"))
        sub(el, "socket_body1", body_path(s.a.body))
        sub(el, "socket_body2", body_path(s.b.body))
        sub(el, "point1", vec(s.a.pos))
        sub(el, "point2", vec(s.b.pos))
        sub(el, "stiffness", fmt(s.stiffness))
        sub(el, "rest_length", fmt(rest))

    def torsional(self, parent, t) -> None:
        j = self.model.joint(t.joint)
        if t.measure in JOINT_CONSTRAINS[j.type] or j.name in self.tree.loop_joints:
            why = "a measure the joint constrains" if t.measure in JOINT_CONSTRAINS[j.type] else "a loop-closing joint"
            self.col.add(t.line, "W834", f"torsional spring '{t.name}' acts on {why} ({t.joint}.{t.measure}), "
                         "which has no OpenSim coordinate: left out", "warning")
            return
        name = self.unique("forceset", t.name, t.line, "torsional spring")
        el = self.sub(parent, "SpringGeneralizedForce", name=name)
        self.sub(el, "coordinate", coordinate_name(t.joint, t.measure))
        self.sub(el, "stiffness", fmt(t.stiffness))
        self.sub(el, "rest_length", fmt(t.rest))
        self.sub(el, "viscosity", "0")

    def load(self, parent, ld) -> None:
        sub = self.sub
        el = sub(parent, "PrescribedForce", name=self.unique("forceset", ld.name, ld.line, "load"))
        sub(el, "socket_frame", body_path(ld.body))
        sub(el, "pointIsGlobal", "false")
        sub(el, "forceIsGlobal", "true" if ld.frame == "world" else "false")
        for setname, values in (("forceFunctions", ld.force), ("pointFunctions", ld.point),
                                ("torqueFunctions", ld.moment)):
            objs = sub(sub(el, "FunctionSet", name=setname), "objects")
            for v in values:
                sub(sub(objs, "Constant"), "value", fmt(v))

    def dropped(self) -> None:
        model, col = self.model, self.col
        roles: dict[str, int] = {}
        first = 0
        for j in model.joints:
            for m in j.measures:
                if m.role in ("driven", "fdk"):
                    roles[m.role] = roles.get(m.role, 0) + 1
                    first = first or m.line
        if roles:
            held = f" ({len(self.locked)} of them locked)" if self.locked else " (unlocked)"
            col.add(first, "W831", "measure roles cannot be expressed in OpenSim: "
                    + ", ".join(f"{n} {r}" for r, n in sorted(roles.items()))
                    + f" measure(s) become coordinates at their neutral values{held} (drivers, couplings "
                    "to task variables, reactions and FDK tolerances are dropped)", "warning")
        for d in model.discs:
            col.add(d.line, "W832", f"disc at '{d.joint}' (area, IDP factor) has no OpenSim equivalent: dropped",
                    "warning")
        if model.hand_load_rule is not None:
            col.add(model.hand_load_rule.line, "W832", "the hand-load rule has no OpenSim equivalent: dropped",
                    "warning")
        for v in model.variables:
            col.add(v.line, "W832", f"task variable '{v.name}' has no OpenSim equivalent: dropped", "warning")
        if model.reference_mass is not None or model.reference_height is not None:
            col.add(model.reference_line, "W832", "the reference subject (mass, height) has no OpenSim equivalent: "
                    "dropped", "warning")
        with_volume = [mu for mu in model.muscles if mu.volume is not None]
        if with_volume:
            names = ", ".join(mu.name for mu in with_volume[:5])
            more = f" and {len(with_volume) - 5} more" if len(with_volume) > 5 else ""
            col.add(with_volume[0].line, "W832", f"muscle volumes (for volume-weighted criteria) have no OpenSim "
                    f"equivalent: dropped for {len(with_volume)} muscle(s): {names}{more}", "warning")
        for c in model.contacts:
            col.add(c.line, "W837", f"contact '{c.name}' (point {c.point.body}.{c.point.name or 'inline'} against "
                    f"plane {c.plane_body}.{c.plane_frame}, distance {fmt(c.distance)} m) has no OpenSim "
                    "equivalent: OpenSim's contact forces (HuntCrossleyForce, ElasticFoundationForce) are compliant "
                    "penalty forces, not a compression-only reaction: dropped", "warning")


def osim_element(model: Model, *, muscle: str = "millard", loops: str = "refuse",
                 col: Collector | None = None, defaults=None, locked=()):
    """The ``OpenSimDocument`` element of ``model``; warnings go to ``col``. ``defaults``: joint
    name → six measures to use as the coordinates' default values instead of the neutral
    posture (e.g. a task posture); ``locked``: (joint, measure) pairs whose coordinates are
    written locked. Raises SpinekitError (E811 loops, E812 loop joint without an OpenSim
    constraint)."""
    if muscle not in MUSCLE_MODELS:
        raise ValueError(f"muscle must be one of {', '.join(MUSCLE_MODELS)}")
    if loops not in LOOP_MODES:
        raise ValueError(f"loops must be one of {', '.join(LOOP_MODES)}")
    col = col if col is not None else Collector(model.source or model.name)
    return _Writer(model, muscle, loops, col, defaults, locked).write()


def osim_string(model: Model, **kw) -> str:
    root = osim_element(model, **kw)
    return etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8").decode("utf-8")


#: what ``to-osim --lock`` locks: none; the FDK measures; every measure whose load spinekit's rigid
#: solver gives to a reaction (FDK measures and drivers with the reaction on)
LOCK_MODES = ("none", "fdk", "reactions")


def locked_measures(model: Model, lock: str = "reactions") -> set[tuple[str, str]]:
    """(joint, measure) pairs written as locked OpenSim coordinates for ``lock`` (`LOCK_MODES`):
    with "reactions", OpenSim's static optimisation leaves to the muscles what spinekit's rigid
    solver leaves to them (docs/opensim.md)."""
    if lock not in LOCK_MODES:
        raise ValueError(f"lock must be one of {', '.join(LOCK_MODES)}, got {lock!r}")
    return {(j.name, m.name) for j in model.joints for m in j.measures
            if lock != "none" and (m.role == "fdk" or (lock == "reactions" and m.role == "driven" and m.reaction))}


def export_osim(model: Model, path, *, muscle: str = "millard", loops: str = "refuse", defaults=None,
                locked=()) -> list[Diagnostic]:
    """Write ``model`` to ``path`` as an OpenSim 4 model (atomically); return the warnings
    (W83x). ``defaults``/``locked`` as in `osim_element`. Raises SpinekitError: E811/E812
    (loops), E813 (cannot write)."""
    from spinekit.core.xmlio import atomic_write

    path = os.fspath(path)
    col = Collector(model.source or model.name)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder) or os.path.isdir(path):
        raise SpinekitError(Diagnostic(path, 0, "E813", "cannot write here: "
                                       + ("the output path is a folder" if os.path.isdir(path)
                                          else f"folder {folder} does not exist")))
    text = osim_string(model, muscle=muscle, loops=loops, col=col, defaults=defaults, locked=locked)
    try:
        atomic_write(path, text)
    except OSError as exc:
        raise SpinekitError(Diagnostic(path, 0, "E813", f"cannot write: {exc.strerror or exc}")) from None
    return col.warnings


class OpenSimExporter(Exporter):
    """OpenSim 4 ``.osim`` (format 40000): bodies, joints as coordinates = measures, muscles,
    bushings, springs, loads. Options: ``muscle`` (``millard`` | ``degroote``), ``loops``
    (``refuse`` | ``constraints``), ``lock`` (``none`` | ``fdk`` | ``reactions``: the
    coordinates written locked, `locked_measures`; ``spinekit to-osim --lock``)."""

    name = "osim"
    description = "OpenSim 4 model (.osim): tree joints with coordinates = measures, muscles, bushings"
    suffixes = (".osim",)

    def __init__(self, muscle: str = "millard", loops: str = "refuse", lock: str = "none"):
        self.muscle = muscle
        self.loops = loops
        self.lock = lock

    def validate(self, source: str = "<plugins>") -> None:
        from spinekit.core.protocols import OptionProblems

        problems = OptionProblems(source)
        problems.check(self.muscle in MUSCLE_MODELS, f"exporter 'osim': muscle must be one of "
                                                     f"{', '.join(MUSCLE_MODELS)} (got {self.muscle!r})")
        problems.check(self.loops in LOOP_MODES, f"exporter 'osim': loops must be one of "
                                                 f"{', '.join(LOOP_MODES)} (got {self.loops!r})")
        problems.check(self.lock in LOCK_MODES, f"exporter 'osim': lock must be one of "
                                                f"{', '.join(LOCK_MODES)} (got {self.lock!r})")
        problems.raise_if_any()

    def export(self, model: Model, path) -> list[str]:
        self.validate()
        self.warnings = export_osim(model, path, muscle=self.muscle, loops=self.loops,
                                    locked=locked_measures(model, self.lock))
        return [os.fspath(path)]
