"""The generated thoracolumbar models: structure, determinism, kinematic determinacy, mass budget,
symmetry and the values the tables give (issue 6)."""

import functools
import math
import os

import numpy as np
import pytest

import spinekit
from spinekit.builders import model_xml
from spinekit.builders.tables import Table, TableError, Tables
from spinekit.cli.info_cmd import summary
from spinekit.cli.main import main
from spinekit.core import kinematics
from spinekit.core.posture import centre_of_mass, neutral_poses

ROOT = os.path.dirname(os.path.dirname(__file__))
XML = os.path.join(ROOT, "models", "xml")
RIB = os.path.join(XML, "thoracolumbar_ribcage.xml")
BARE = os.path.join(XML, "thoracolumbar_noribcage.xml")
LEVELS = [f"T{i}" for i in range(1, 13)] + [f"L{i}" for i in range(1, 6)]
RIBS = [f"rib_{n}_{s}" for n in range(1, 11) for s in "lr"]
THORAX = [f"T{i}" for i in range(1, 13)]
DEG = math.pi / 180


@pytest.fixture(scope="module")
def rib():
    return spinekit.load_model(RIB)


@pytest.fixture(scope="module")
def bare():
    return spinekit.load_model(BARE)


@pytest.fixture(scope="module")
def tables():
    return Tables("thoracolumbar")


# --------------------------------------------------------------------------- structure


def test_info_of_the_ribcage_model(rib):
    info = summary(rib)
    for name in LEVELS + RIBS + ["sternum", "pelvis"]:
        assert name in info["bodies"]
    assert len(info["bodies"]) == 39
    assert info["loops"] >= 10 and info["loops"] == 19
    assert info["muscles"] >= 377
    assert info["redundant_constraints"] == []
    assert info["elastic_elements"] == 17 + 20 + 18 + 108


def test_info_of_the_variant(rib, bare):
    info = summary(bare)
    assert not any(b.startswith("rib") or b == "sternum" for b in info["bodies"])
    assert sorted(info["bodies"]) == sorted(LEVELS + ["pelvis"])
    assert info["loops"] == 0
    assert info["total_mass"] == pytest.approx(rib.total_mass, abs=1e-6)
    assert info["elastic_elements"] == 17


def test_muscle_sets(rib, bare):
    groups = [m.group.split(":")[0] for m in rib.muscles]
    assert groups.count("lumbar") == 210 and groups.count("thoracic") == 226
    assert groups.count("lumbar") >= 150
    # the variant keeps every fascicle (those on ribs now on the vertebrae that took the ribs)
    bare_groups = [m.group.split(":")[0] for m in bare.muscles]
    assert bare_groups.count("lumbar") == 210 and bare_groups.count("thoracic") == 226
    assert sorted(m.name for m in bare.muscles) == sorted(m.name for m in rib.muscles)
    assert all(p.body in LEVELS + ["pelvis"] for m in bare.muscles for p in m.path)


def test_cli_build_equals_committed_files(tmp_path, capsys):
    """Determinism: the builder's output is byte-identical to the committed XML."""
    out = tmp_path / "tl.xml"
    assert main(["build", "thoracolumbar", "-o", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == open(RIB, encoding="utf-8").read()
    out2 = tmp_path / "tl_bare.xml"
    assert main(["build", "thoracolumbar", "--no-ribcage", "-o", str(out2)]) == 0
    assert out2.read_text(encoding="utf-8") == open(BARE, encoding="utf-8").read()
    assert model_xml(ribcage=True) == out.read_text(encoding="utf-8")  # and again the same


# --------------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("which", ["rib", "bare"])
def test_kinematically_determinate_with_drivers_and_fdk(which, request):
    model = request.getfixturevalue(which)
    rep = kinematics.rank_report(model, kinds=("constrained", "driven", "fdk"))
    assert rep.mobility == 0
    assert rep.redundant == ()
    assert rep.rank == rep.n_equations == rep.n_coords  # square: every FDK measure independent
    assert kinematics.redundant_constraints(model) == []


def test_ribcage_fdk_choice(rib):
    fdk = sorted(f"{j.name}.{m.name}" for j in rib.joints for m in j.measures if m.role == "fdk" and j.name[:2] in "CVCS")
    expected = sorted([f"CV_{n}_{s}.rz" for n in range(1, 11) for s in "lr" if (n, s) != (1, "r")] + ["CS_2_l.rx"])
    assert fdk == expected
    # without the sternal-spin measure the ribcage would keep one degree of freedom
    import dataclasses

    from spinekit.core.model import MeasureSpec

    j = rib.joint("CS_2_l")
    free = dataclasses.replace(j, measures=tuple(MeasureSpec(m.name, "free") if m.role == "fdk" else m for m in j.measures))
    m2 = dataclasses.replace(rib, joints=tuple(free if x.name == "CS_2_l" else x for x in rib.joints))
    assert kinematics.rank_report(m2, kinds=("constrained", "driven", "fdk")).mobility == 1


def test_flexion_is_shared_by_the_rhythm(rib):
    st = kinematics.solve_frame(rib, variables={"flexion": (40 * DEG, 0.0, 0.0)}, velocities=False)
    assert st.converged
    ivj = [f"{a}{b}" for a, b in zip(LEVELS[:-1] + ["L5"], LEVELS[1:] + ["S1"])]
    total = sum(st.measure(j, "rz") for j in ivj)
    assert total == pytest.approx(-40 * DEG, abs=1e-3)  # flexion = negative rz, shared fully
    lumbar = sum(st.measure(j, "rz") for j in ("L1L2", "L2L3", "L3L4", "L4L5", "L5S1"))
    assert lumbar == pytest.approx(-40 * DEG * 60 / 68, abs=1e-3)


def test_pelvis_tilt_is_negative_rz(rib):
    j = rib.joint("pelvis_ground")
    assert all(m.role == "driven" and m.reaction for m in j.measures)
    assert j.measure_map["rz"].driver.couplings == (("pelvis-tilt", -1.0),)


# --------------------------------------------------------------------------- masses


def _com(model, names, poses):
    m = sum(model.body(n).mass for n in names)
    acc = sum(model.body(n).mass * (poses.pose(n)[0] + poses.pose(n)[1] @ np.asarray(model.body(n).com)) for n in names)
    return m, acc / m


def test_mass_budget_and_thoracic_com(rib, bare, tables):
    pr, pb = neutral_poses(rib), neutral_poses(bare)
    m1, c1 = _com(rib, THORAX + RIBS + ["sternum"], pr)
    m2, c2 = _com(bare, THORAX, pb)
    assert m1 == pytest.approx(m2, abs=1e-6)
    assert np.linalg.norm(c1 - c2) <= 1e-3
    assert np.linalg.norm(c1 - c2) <= 1e-6  # lumping keeps every point mass where it was
    assert np.allclose(centre_of_mass(rib, pr), centre_of_mass(bare, pb), atol=1e-6)
    # reference subject 70 kg: table masses of the 78 kg source model scaled by 70/78
    M = tables.masses
    assert rib.reference_mass == 70 and rib.reference_height == 1.68
    for name in ("L4", "T7", "rib_5_r", "sternum"):
        assert rib.body(name).mass == pytest.approx(float(M.row(name)["mass_kg"]) * 70 / 78, rel=1e-8)
    table_total = sum(float(M.row(n)["mass_kg"]) for n in LEVELS + RIBS + ["sternum", "pelvis_sacrum"])
    assert rib.total_mass == pytest.approx(table_total * 70 / 78, rel=1e-8)


def test_head_neck_load(rib):
    (load,) = rib.loads
    assert load.body == "T1" and load.name == "head_neck"
    assert load.force == pytest.approx((0.0, -5.41 * 70 / 78 * 9.81, 0.0))
    # 80 mm above the T1 superior endplate centre (masses.csv)
    pr = neutral_poses(rib)
    r, R = pr.pose("T1")
    p = r + R @ np.asarray(load.point)
    top = r + R @ np.array([0.0, (14.7 + 15.0) / 2 / 1000 / 2, 0.0])
    assert p - top == pytest.approx((0.0, 0.08, 0.0), abs=1e-6)


def test_hand_load_rule(rib, bare):
    for model in (rib, bare):
        r = model.hand_load_rule
        assert r.reference == ("pelvis", "L5S1")
        assert r.bodies == ("T1", "T2", "T3", "T4", "T5", "T6")
        assert r.shoulder == ("T2", "shoulder")
        assert r.arm_mass_fraction == pytest.approx(2 * (0.0271 + 0.0162 + 0.0061))
        assert 0.4 < r.arm_com_fraction < 0.55
        assert r.hanging_hands[1] == pytest.approx(-(0.2817 + 0.2689 + 0.79 * 0.0862) * 1.68 / 1.741, abs=1e-6)


# --------------------------------------------------------------------------- symmetry


def _mirror(name):
    import re

    return re.sub(r"_([lr])(?=$|_)", lambda m: "_" + ("l" if m.group(1) == "r" else "r"), name)


def _flip(v):
    return np.asarray(v) * np.array([1.0, 1.0, -1.0])


@pytest.mark.parametrize("which", ["rib", "bare"])
def test_left_right_symmetry(which, request):
    model = request.getfixturevalue(which)
    P = neutral_poses(model)

    def world(p):
        r, R = P.pose(p.body)
        return r + R @ np.asarray(p.pos)

    muscles = model.muscle_map
    rights = [m for m in model.muscles if m.name.endswith("_r")]
    assert 2 * len(rights) == len(model.muscles)
    for m in rights:
        left = muscles[_mirror(m.name)]
        assert left.strength == m.strength
        assert [_mirror(p.body) for p in m.path] == [p.body for p in left.path]
        a = np.array([world(p) for p in m.path])
        b = np.array([world(p) for p in left.path])
        assert np.allclose(_flip(a), b, atol=1e-9), m.name
    for b in model.bodies:
        if b.name.endswith("_r"):
            o = model.body(_mirror(b.name))
            assert o.mass == b.mass
            ca = P.pose(b.name)[0] + P.pose(b.name)[1] @ np.asarray(b.com)
            cb = P.pose(o.name)[0] + P.pose(o.name)[1] @ np.asarray(o.com)
            assert np.allclose(_flip(ca), cb, atol=1e-9)
        elif not b.name.endswith("_l"):  # midline bodies: COM on the midline
            c = P.pose(b.name)[0] + P.pose(b.name)[1] @ np.asarray(b.com)
            assert abs(c[2]) < 1e-9
    for s in model.springs:
        if s.name.endswith("_r"):
            o = {x.name: x for x in model.springs}[_mirror(s.name)]
            assert o.stiffness == s.stiffness
            assert np.allclose(_flip(world(s.a)), world(o.a), atol=1e-9)


# --------------------------------------------------------------------------- values from the tables


def test_disc_bushings_and_discs(rib, bare, tables):
    D = tables.discs
    b = {x.name: x for x in rib.bushings}["disc_L4L5"]
    laws = {lw.measure: lw for lw in b.laws}
    assert set(laws) == {"tx", "ty", "tz", "rz", "rx", "ry"}
    assert laws["rz"].stiffness == pytest.approx(2.6 / DEG)  # extension (+rz)
    assert laws["rz"].stiffness_negative == pytest.approx(1.8 / DEG)  # flexion (−rz)
    assert laws["ty"].stiffness == pytest.approx(1870e3)
    assert {d.joint: d for d in rib.discs}["L4L5"].area == pytest.approx(1800e-6)
    assert len(rib.discs) == 17 and all(d.idp_factor == 1.5 for d in rib.discs)
    # no-ribcage: thoracic rotational stiffness raised by the Mannen et al. factors
    for jn in ("T1T2", "T6T7", "T10T11", "L4L5"):
        r = D.row(jn)
        a = {lw.measure: lw for lw in {x.name: x for x in rib.bushings}[f"disc_{jn}"].laws}
        c = {lw.measure: lw for lw in {x.name: x for x in bare.bushings}[f"disc_{jn}"].laws}
        assert c["rz"].stiffness_negative == pytest.approx(a["rz"].stiffness_negative * float(r["noribcage_factor_flexext"]))
        assert c["rx"].stiffness == pytest.approx(a["rx"].stiffness * float(r["noribcage_factor_latbend"]))
        assert c["ry"].stiffness == pytest.approx(a["ry"].stiffness * float(r["noribcage_factor_axrot"]))
        assert c["ty"].stiffness == a["ty"].stiffness


def test_ribcage_elastic_elements(rib):
    tors = {t.name: t for t in rib.torsional_springs}
    assert len(tors) == 20 and all(t.measure == "rz" and t.joint.startswith("CV_") for t in tors.values())
    assert tors["CVT_5_r"].stiffness == pytest.approx(0.0152 / DEG)
    cart = [b for b in rib.bushings if b.name.startswith("cartilage_")]
    assert len(cart) == 18 and {b.joint for b in cart} == {f"CS_{n}_{s}" for n in range(2, 11) for s in "lr"}
    laws = {lw.measure: lw.stiffness for lw in cart[0].laws}
    # C start values (50 N/mm, 20 N/mm, 0.2 N·m/deg, intercostal 2 N/mm) × the calibration factor
    # 0.0106 (ribcage_stiffness.csv, docs/model.md §5)
    assert laws["tx"] == pytest.approx(530.0) and laws["ty"] == pytest.approx(212.0)
    assert laws["rz"] == pytest.approx(0.00212 / DEG)
    assert len(rib.springs) == 108 and all(s.stiffness == pytest.approx(21.2) for s in rib.springs)
    assert rib.joint("CS_1_l").type == "spherical" and rib.joint("CS_5_r").type == "six-dof"


def test_costovertebral_axis_runs_head_to_tubercle(rib):
    P = neutral_poses(rib)
    from spinekit.core.posture import frame_pose

    for name in ("CV_1_l", "CV_6_r", "CV_10_l"):
        j = rib.joint(name)
        o, R = frame_pose(rib, P, j.child, j.child_frame)
        body = rib.body(j.child)
        head = P.pose(j.child)[0] + np.asarray(body.point_map["head"].pos)
        tub = P.pose(j.child)[0] + np.asarray(body.point_map["tubercle"].pos)
        assert np.allclose(o, head, atol=1e-7)
        assert np.allclose(R[:, 2], (tub - head) / np.linalg.norm(tub - head), atol=1e-5)


def test_muscle_strength_is_pcsa_times_specific_tension(rib, tables):
    Mt = tables.muscles
    sigma = float(tables.specific_tension.row("default")["specific_tension_n_per_cm2"])
    for name in ("MF_m2t_2_r", "Ps_L3_TP_l", "ICE_4_5_2_r", "SST_T8_T3_l"):
        csv_name = {"MF_m2t_2_r": "MF_m2t.2_r"}.get(name, name)
        row = Mt.row(csv_name)
        partner = Mt.row(_mirror(csv_name))
        pcsa = (float(row["pcsa_cm2"]) + float(partner["pcsa_cm2"])) / 2
        assert rib.muscle_map[name].strength == pytest.approx(pcsa * sigma, rel=1e-9)


def test_rhythm_couplings(rib, tables):
    lum = {j.name: j for j in rib.joints}
    shares = {"lumbar-flexion": 0.0, "thoracic-flexion": 0.0, "lateral-bending": 0.0, "axial-rotation": 0.0}
    for name in [f"{a}{b}" for a, b in zip(LEVELS[:-1] + ["L5"], LEVELS[1:] + ["S1"])]:
        j = lum[name]
        assert j.type == "six-dof" and j.parent != j.child
        for mn, sign in (("rz", -1), ("rx", 1), ("ry", 1)):
            spec = j.measure_map[mn]
            assert spec.role == "driven" and not spec.reaction
            ((var, c),) = spec.driver.couplings
            assert np.sign(c) == sign
            shares[var] += abs(c)
        for t in ("tx", "ty", "tz"):
            assert j.measure_map[t].role == "fdk" and j.measure_map[t].tolerance > 0
    assert shares["lumbar-flexion"] == pytest.approx(1.0, abs=1e-3)
    assert shares["thoracic-flexion"] == pytest.approx(1.0, abs=1e-3)
    assert shares["lateral-bending"] == pytest.approx(1.0, abs=2e-3)
    assert shares["axial-rotation"] == pytest.approx(1.0, abs=2e-3)
    v = {x.name: x for x in rib.variables}
    assert v["lumbar-flexion"].source == v["thoracic-flexion"].source == "flexion"
    assert v["lumbar-flexion"].fraction + v["thoracic-flexion"].fraction == pytest.approx(1.0, abs=1e-6)


def test_no_muscle_passes_through_an_intermediate_vertebral_body(rib):
    """The via-point rule keeps paths out of the vertebral bodies they cross (standing)."""
    from spinekit.builders.tables import Tables as _T
    from spinekit.builders.thoracolumbar import CHAIN, Geometry

    g = Geometry(_T("thoracolumbar"))
    P = neutral_poses(rib)
    for m in rib.muscles:
        pts = [P.pose(p.body)[0] + P.pose(p.body)[1] @ np.asarray(p.pos) for p in m.path]
        for a, b in zip(pts, pts[1:]):
            for t in np.linspace(0.0, 1.0, 21):
                q = a + t * (b - a)
                for name, v in g.v.items():
                    loc = v.localize(q)
                    if abs(loc[1]) < v.h / 2 and (loc[0] / (v.D / 2)) ** 2 + (loc[2] / (v.W / 2)) ** 2 < 0.95:
                        ends = {m.path[0].body, m.path[-1].body}
                        assert name in ends or not any(e in CHAIN for e in ends), (m.name, name)


def test_tables_refuse_values_without_source():
    t = Table("discs", [{"joint": "X", "disc_area_mm2": "100", "disc_area_source": ""}])
    with pytest.raises(TableError, match="no source"):
        t.num("X", "disc_area_mm2")
    t = Table("discs", [{"joint": "X", "disc_area_mm2": "", "disc_area_source": "somebody"}])
    with pytest.raises(TableError, match="empty"):
        t.num("X", "disc_area_mm2")
    with pytest.raises(TableError, match="no documented source"):
        Table("discs", [{"joint": "X", "mystery": "1"}]).num("X", "mystery")


# --------------------------------------------------------------------------- studies (issue 6)

TASKS = os.path.join(ROOT, "models", "tasks")
SHIPPED_TASKS = sorted(f[:-4] for f in os.listdir(TASKS) if f.endswith(".xml"))


@functools.lru_cache(maxsize=2)
def _model(model_path):
    return spinekit.load_model(model_path)  # immutable: shared by the studies below


def _run(model_path, task, solver="fdk"):
    from spinekit.core.study import run_study
    from spinekit.core.task import load_task

    return run_study(_model(model_path), load_task(os.path.join(TASKS, task + ".xml")),
                     criterion="polynomial", solver=solver)


@pytest.mark.parametrize("path", [RIB, BARE], ids=["ribcage", "noribcage"])
def test_standing_with_fdk(path):
    """Issue 6: standing, 70 kg / 1.68 m, polynomial p = 3, solver `fdk`: converged; L4-L5
    compression 400-700 N; left and right muscle forces equal within 1 %; lateral shear ≈ 0."""
    res = _run(path, "standing")
    assert res.task.subject_mass == 70 and res.task.subject_height == 1.68
    f = res.frames[0]
    assert f.converged and f.solution.extra["fdk_residuals"]
    loads = {jl.joint: jl for jl in f.joint_loads}
    # issue 6's range; independent reference: Wilke et al. 1999 measured 0.50 MPa at L4-L5 in
    # relaxed standing, 0.50 MPa × 1800 mm² / 1.5 = 600 N (../shared/reference/in_vivo)
    assert 400.0 <= loads["L4L5"].compression <= 700.0
    assert max(abs(jl.shear_lat) for jl in f.joint_loads) < 0.05  # N
    force = {m: fm for m, fm, _ in f.muscles}
    top = max(force.values())
    for m, fr in force.items():
        if m.endswith("_r"):
            fl = force[_mirror(m)]
            assert abs(fr - fl) <= 0.01 * max(fr, fl) + 1e-4 * top, (m, fr, fl)


# Tasks that do not converge with `fdk` yet (F601 or R501): {(variant, task): reason}, run as
# strict expected failures, so the list must shrink when the model or the solver improves.
# Empty since the partitioned search and the mirrored restart of `fdk` (docs/fdk.md §3).
# Wall times: benchmarks/fdk.py --tasks.
FDK_OPEN: dict = {}


@pytest.mark.parametrize("variant,task", [pytest.param(v, t, marks=[pytest.mark.slow] if v == "ribcage" else [])
                                          for v in ("ribcage", "noribcage") for t in SHIPPED_TASKS])
def test_every_shipped_task_converges_with_fdk(variant, task, request):
    """Issue 6: every shipped task with `fdk` on both variants (the variant without ribcage runs
    in about 0.1-0.5 s per frame and is part of the fast suite; the ribcage model is slow)."""
    from spinekit.core.errors import SpinekitError

    if (variant, task) in FDK_OPEN:
        request.applymarker(pytest.mark.xfail(strict=True, raises=SpinekitError,
                                              reason=FDK_OPEN[(variant, task)]))
    res = _run(RIB if variant == "ribcage" else BARE, task)
    assert all(f.converged for f in res.frames)


def test_muscle_path_points_are_spaced(rib, bare, tables, tmp_path):
    """No two consecutive points of a shipped muscle path closer than model_choices.csv's
    ``via_min_spacing_m`` in the standing posture: two points that close on different vertebrae
    met in ordinary postures (spinalis thoracis, pelvis tilt 12° at half stiffness: M209)."""
    from spinekit.core.paths import path_set
    from spinekit.core.study import run_study

    spacing = tables.choice("via_min_spacing_m")
    for model in (rib, bare):
        lengths = path_set(model).evaluate(neutral_poses(model)).segment_lengths
        assert lengths.min() >= spacing
    task = tmp_path / "tilt.xml"
    task.write_text('<task name="tilt" frames="1"><subject mass="70" height="1.68"/>'
                    '<posture flexion="0" pelvis-tilt="12"/></task>')
    res = run_study(bare, spinekit.load_task(str(task)), solver="fdk", settings={"stiffness_scale": 0.5})
    assert res.converged


def test_cli_build_says_which_table_value_has_no_source(tmp_path, capsys, monkeypatch):
    """U902: a table value without its source is refused with the table, row and column, and no
    model file is written."""
    from spinekit.builders import tables

    real = tables._read

    def without_source(model, name):
        rows = real(model, name)
        if name != "discs":
            return rows
        first = [(k, "" if k == "disc_area_source" else v) for k, v in rows[0]]
        return (tuple(first),) + rows[1:]

    monkeypatch.setattr(tables, "_read", without_source)
    out = tmp_path / "tl.xml"
    assert main(["build", "thoracolumbar", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("spinekit/data/thoracolumbar:0: U902: parameter table problem: discs.csv row 'T1T2': "
                          "'disc_area_mm2' has no source")
    assert "Traceback" not in err and not out.exists()


def test_every_number_in_the_model_tables_has_its_source_text():
    """Every cell that holds a number, read by a builder or not, has a non-empty source (or
    note) cell in the column `SOURCE_COLUMNS` names for it (ribs.csv inclination_deg and
    cartilage_length_mm, sternum.csv segment_length_mm and the rhythm.csv alternatives had
    none mapped)."""
    from spinekit.builders.tables import KEYS, NOT_VALUES, TableError, load_table

    problems = []
    for name in KEYS:
        table = load_table("thoracolumbar", name)
        for column in table.rows[0]:
            if column.endswith(("_source", "_note", "_confidence")) or column in ("source", "note", "confidence") \
                    or column in NOT_VALUES.get(name, ()):
                continue
            rows = [r for r in table.rows if _is_number(r[column])]
            if not rows:
                continue
            try:
                src = table.source_column(column)
            except TableError as exc:
                problems.append(str(exc))
                continue
            problems += [f"{name}.csv {r[next(iter(r))]}: {column} has no text in {src}"
                         for r in rows if not r.get(src, "").strip()]
    assert not problems, problems


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def test_a_positive_rib_rotation_raises_the_right_ribs_and_lowers_the_left(rib):
    """The sign of CV_<n>_<s>.rz (docs/outputs.md): the rotation is about the parent frame's z
    axis, head → tubercle, which points backwards and to the right on the right and to the left
    on the left, so +rz moves a right rib's sternal end up (elevation) and a left rib's down."""
    from spinekit.core.posture import frame_pose, neutral_poses

    P = neutral_poses(rib)
    for n in range(1, 11):
        for side, sign in (("r", 1.0), ("l", -1.0)):
            cv, cs = rib.joint_map[f"CV_{n}_{side}"], rib.joint_map[f"CS_{n}_{side}"]
            o, R = frame_pose(rib, P, cv.parent, cv.parent_frame)
            end, _ = frame_pose(rib, P, cs.parent, cs.parent_frame)  # the rib's costosternal end
            assert cs.parent == cv.child == f"rib_{n}_{side}"
            up = np.cross(R[:, 2], end - o)[1]  # m/s upward per rad/s of +rz
            assert sign * up > 0.05, (n, side, up)
