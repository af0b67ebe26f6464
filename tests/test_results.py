"""Disc-frame resolution, IDP arithmetic and atomic output folders."""

import dataclasses
import math
import os

import numpy as np
import pytest

from spinekit.core.model import Body, Disc, Frame, Joint, MeasureSpec, Model, MEASURES
from spinekit.core.posture import neutral_poses
from spinekit.core.results import OutputFolder, child_wrench, disc_frame, idp_mpa, joint_load
from spinekit.core.spatial import measures_and_jacobian, rot_zxy
from spinekit.core.errors import Diagnostic, SpinekitError


def _tilted_model(alpha, beta=0.0):
    """Inferior body 'lo' (welded to ground) and superior 'up' on a six-dof joint whose parent
    frame is tilted by alpha about z; the child frame is rotated a further beta about z."""
    lo = Body("lo", 1.0, inertia=(0.01,) * 3 + (0,) * 3, pos=(0, 0, 0), orientation=(0, 0, 0),
              frames=(Frame("disc", (0.01, 0.05, 0.0), (alpha, 0.0, 0.0)),))
    up = Body("up", 1.0, inertia=(0.01,) * 3 + (0,) * 3,
              frames=(Frame("disc", (0.0, -0.02, 0.0), (0.0, 0.0, 0.0)),))
    ms = tuple(MeasureSpec(n, "free") for n in MEASURES)
    weld = Joint("g", "weld", "ground", "lo", measures=tuple(MeasureSpec(n, "constrained") for n in MEASURES))
    j = Joint("disc", "six-dof", "lo", "up", "disc", "disc", ms)
    m = Model("tilt", (lo, up), (weld, j), discs=(Disc("disc", 1500e-6, 1.5),))
    poses = neutral_poses(m)
    if beta:
        # rotate the superior body about the disc centre by beta about the parent z axis
        from spinekit.core.posture import tree_poses
        poses = tree_poses(m, {"disc": np.array([0, 0, 0, beta, 0, 0])})
    return m, poses


def _tau_for(m, poses, F_world, M_about_disc=np.zeros(3)):
    """Generalized measure forces whose wrench on the child is F at the disc centre plus M."""
    ra, Ra = poses.pose("lo")
    rb, Rb = poses.pose("up")
    fa, fb = m.frame("lo", "disc"), m.frame("up", "disc")
    _, _, Jb = measures_and_jacobian(ra, Ra, np.array(fa.origin), rot_zxy(fa.orientation),
                                     rb, Rb, np.array(fb.origin), rot_zxy(fb.orientation))
    pC = rb + Rb @ np.array(fb.origin)
    w = np.concatenate([F_world, M_about_disc + np.cross(pC - rb, F_world)])
    return np.linalg.solve(Jb.T, w)


@pytest.mark.parametrize("alpha", [0.0, math.radians(25.0), math.radians(-40.0)])
@pytest.mark.parametrize("fy", [500.0, -200.0])  # compression, and tension (a negative IDP, not |F|)
def test_known_force_on_tilted_disc(alpha, fy):
    m, poses = _tilted_model(alpha)
    F = np.array([30.0, fy, -12.0])  # world force of the inferior on the superior body
    load = joint_load(m, poses, "disc", _tau_for(m, poses, F))
    n = np.array([-math.sin(alpha), math.cos(alpha), 0.0])  # disc normal: parent y tilted by alpha
    a = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    assert load.compression == pytest.approx(F @ n, rel=1e-12)
    assert load.shear_ap == pytest.approx(F @ a, rel=1e-12)
    assert load.shear_lat == pytest.approx(-12.0, rel=1e-12)
    assert load.moment_fe == pytest.approx(0.0, abs=1e-9)
    assert load.idp_mpa == pytest.approx(1.5 * (F @ n) / 1500e-6 / 1e6)


def test_disc_frame_is_halfway_between_the_joint_frames():
    beta = math.radians(10.0)
    m, poses = _tilted_model(math.radians(20.0), beta)
    _, R = disc_frame(m, poses, "disc")
    mid = math.radians(20.0) + beta / 2
    assert np.allclose(R, rot_zxy((mid, 0.0, 0.0)), atol=1e-12)


def test_disc_frame_with_translations_and_rotations_about_every_axis():
    """The disc centre is the child joint frame's origin (it moves with the disc's FDK
    translations), and the disc frame is the half rotation: parent → disc equals disc → child,
    for a rotation about all three axes (the z-only test above cannot see axes mixed up)."""
    from spinekit.core.posture import frame_pose, tree_poses

    m, _ = _tilted_model(math.radians(15.0))
    poses = tree_poses(m, {"disc": np.array([0.003, 0.001, -0.002, 0.2, 0.1, -0.15])})
    origin, R = disc_frame(m, poses, "disc")
    pC, RC = frame_pose(m, poses, "up", "disc")
    pP, RP = frame_pose(m, poses, "lo", "disc")
    assert np.allclose(origin, pC, atol=1e-15) and not np.allclose(origin, pP, atol=1e-4)
    half = RP.T @ R
    assert np.allclose(half @ half, RP.T @ RC, atol=1e-12) and np.allclose(half.T @ half, np.eye(3), atol=1e-12)
    assert not np.allclose(half, np.eye(3), atol=1e-3)


def test_idp_uses_each_discs_own_factor(tmp_path):
    """IDP = k·F/A with the disc's k from the model file, not the default 1.5 (every shipped disc
    has 1.5, so a factor ignored or not read could not be seen)."""
    m, poses = _tilted_model(0.0)
    m = dataclasses.replace(m, discs=(Disc("disc", 1500e-6, 1.3),))
    load = joint_load(m, poses, "disc", _tau_for(m, poses, np.array([0.0, 600.0, 0.0])))
    assert load.compression == pytest.approx(600.0)
    assert load.idp_mpa == pytest.approx(1.3 * 600.0 / 1500e-6 / 1e6)
    # from the model file, through a run and back through the writer
    from spinekit.core.study import run_study
    from spinekit.core.task import load_task
    from spinekit.core.xmlio import load_model, write_model

    src = os.path.join(os.path.dirname(os.path.dirname(__file__)), "models", "xml", "examples", "lumbar_small.xml")
    text = open(src, encoding="utf-8").read().replace('<disc joint="L4L5" area="1800" idp-factor="1.5"/>',
                                                      '<disc joint="L4L5" area="1800" idp-factor="1.3"/>')
    path = tmp_path / "k.xml"
    path.write_text(text, encoding="utf-8")
    model = load_model(path)
    task = tmp_path / "t.xml"
    task.write_text('<task name="s" frames="1"><posture lumbar-flexion="10"/></task>')
    res = run_study(model, load_task(str(task)), solver="rigid")
    loads = {jl.joint: jl for jl in res.frames[0].joint_loads}
    assert loads["L4L5"].idp_mpa == pytest.approx(1.3 * loads["L4L5"].compression / 1800e-6 / 1e6)
    assert loads["L5S1"].idp_mpa == pytest.approx(1.5 * loads["L5S1"].compression / 1700e-6 / 1e6)
    back = tmp_path / "back.xml"
    write_model(model, back)
    assert {d.joint: d.idp_factor for d in load_model(back).discs} == {"L5S1": 1.5, "L4L5": 1.3}


def test_moment_is_resolved_about_the_disc_centre():
    m, poses = _tilted_model(0.0)
    F = np.array([0.0, 100.0, 0.0])
    M = np.array([0.0, 0.0, 7.5])  # extension moment about z at the disc centre
    F_out, M_out = child_wrench(m, poses, "disc", _tau_for(m, poses, F, M))
    assert np.allclose(F_out, F) and np.allclose(M_out, M)
    assert joint_load(m, poses, "disc", _tau_for(m, poses, F, M)).moment_fe == pytest.approx(7.5)


@pytest.mark.parametrize("alpha", [math.radians(25.0), math.radians(-40.0)])
def test_known_moment_on_tilted_disc(alpha):
    # a moment with all three world components, resolved on the disc axes by hand:
    # lateral bending about the disc's anterior axis a, axial about its normal n, FE about z
    m, poses = _tilted_model(alpha)
    F, M = np.array([10.0, 200.0, 5.0]), np.array([2.0, 3.0, 5.0])
    load = joint_load(m, poses, "disc", _tau_for(m, poses, F, M))
    n = np.array([-math.sin(alpha), math.cos(alpha), 0.0])
    a = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    assert load.moment_lb == pytest.approx(M @ a, rel=1e-12)
    assert load.moment_axial == pytest.approx(M @ n, rel=1e-12)
    assert load.moment_fe == pytest.approx(5.0, rel=1e-12)


def test_joint_loads_csv_columns_are_the_named_components():
    from types import SimpleNamespace
    from spinekit.core.results import JointLoad
    from spinekit.core.study import joint_loads_table
    jl = JointLoad("L4L5", 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
    frame = SimpleNamespace(index=0, time=0.0, joint_loads=[jl])
    header, row = joint_loads_table(SimpleNamespace(frames=[frame])).splitlines()[:2]
    got = dict(zip(header.split(","), row.split(",")))
    assert {k: float(got[k]) for k in ("compression_n", "shear_ap_n", "shear_lat_n", "moment_lb_nm",
                                       "moment_axial_nm", "moment_fe_nm", "idp_mpa")} == {
        "compression_n": 1, "shear_ap_n": 2, "shear_lat_n": 3, "moment_lb_nm": 4, "moment_axial_nm": 5,
        "moment_fe_nm": 6, "idp_mpa": 7}


def test_idp_arithmetic():
    # 800 N on Wilke's 1800 mm² L4-L5 disc with k = 1.5: 0.667 MPa
    assert idp_mpa(800.0, 1800e-6, 1.5) == pytest.approx(0.6666666667)
    assert idp_mpa(800.0, 1800e-6) == pytest.approx(0.6666666667)  # Nachemson's 1.5 by default
    assert idp_mpa(800.0, 1800e-6, 1.0) == pytest.approx(0.4444444444)
    assert idp_mpa(0.0, 1e-3) == 0.0


def test_disc_frame_reads_each_bodys_own_frame():
    """Joint frames of different names (``inf`` on the inferior body, ``sup`` on the superior)
    and a decoy frame named ``sup`` on the inferior body: the disc frame is halfway between the
    frames the joint names, not those of the other name."""
    from spinekit.core.posture import tree_poses

    alpha, beta = math.radians(20.0), math.radians(10.0)
    lo = Body("lo", 1.0, inertia=(0.01,) * 3 + (0,) * 3, pos=(0, 0, 0), orientation=(0, 0, 0),
              frames=(Frame("inf", (0.01, 0.05, 0.0), (alpha, 0.0, 0.0)),
                      Frame("sup", (0.0, 0.3, 0.0), (-1.0, 0.4, 0.2))))
    up = Body("up", 1.0, inertia=(0.01,) * 3 + (0,) * 3,
              frames=(Frame("sup", (0.0, -0.02, 0.0), (0.0, 0.0, 0.0)),
                      Frame("inf", (0.0, 0.1, 0.0), (0.7, -0.3, 0.0))))
    weld = Joint("g", "weld", "ground", "lo", measures=tuple(MeasureSpec(n, "constrained") for n in MEASURES))
    j = Joint("disc", "six-dof", "lo", "up", "inf", "sup", tuple(MeasureSpec(n, "free") for n in MEASURES))
    m = Model("named", (lo, up), (weld, j))
    poses = tree_poses(m, {"disc": np.array([0, 0, 0, beta, 0, 0])})
    origin, R = disc_frame(m, poses, "disc")
    assert np.allclose(R, rot_zxy((alpha + beta / 2, 0.0, 0.0)), atol=1e-12)
    rb, Rb = poses.pose("up")
    assert origin == pytest.approx(rb + Rb @ np.array([0.0, -0.02, 0.0]), abs=1e-12)


def test_output_folder_is_atomic(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError):
        with OutputFolder(out) as f:
            f.write("a.csv", "x\n")
            raise RuntimeError("boom")
    assert not out.exists() and not any(p.name.startswith(".tmp-") for p in tmp_path.iterdir())
    with OutputFolder(out) as f:
        f.write_json("manifest.json", {"converged": True, "versions": {"spinekit": "0.1.0"}})  # a run's
        f.commit()
    assert (out / "manifest.json").exists()
    with OutputFolder(out) as f:  # replacing an existing folder
        f.write("b.csv", "y\n")
        f.commit()
    assert sorted(os.listdir(out)) == ["b.csv"]


def test_a_users_folder_that_looks_like_output_is_not_replaced(tmp_path):
    """X009 for a folder whose manifest.json spinekit did not write, or whose runs/ holds a
    user's files; a run's own folder (its manifest names spinekit) is replaced."""
    from spinekit.core.results import check_output

    user = tmp_path / "u"
    (user / "runs" / "p").mkdir(parents=True)
    (user / "manifest.json").write_text('{"name": "npm-pkg"}')
    (user / "thesis.csv").write_text("a,b\n")
    with pytest.raises(SpinekitError) as e:
        OutputFolder(user)
    assert e.value.diagnostics[0].code == "X009"
    (user / "manifest.json").write_text('{"versions": {"spinekit": "0.1.0"}}')
    (user / "runs" / "p" / "notes.md").write_text("keep")
    with pytest.raises(SpinekitError) as e:
        OutputFolder(user)
    assert "runs/p" in str(e.value)
    assert (user / "runs" / "p" / "notes.md").read_text() == "keep" and (user / "thesis.csv").exists()
    # a validation's folder: summary.json of spinekit's and runs/<task>/ with their manifests
    ok = tmp_path / "v"
    (ok / "runs" / "t").mkdir(parents=True)
    (ok / "summary.json").write_text('{"model": "m.xml", "solver": "rigid", "criterion": "polynomial"}')
    (ok / "runs" / "t" / "manifest.json").write_text('{"versions": {"spinekit": "0.1.0"}}')
    (ok / "runs" / "t" / "joint_loads.csv").write_text("frame\n")
    check_output(str(ok))
    with OutputFolder(ok) as f:
        f.write("a.csv", "x\n")
        f.commit()
    assert sorted(os.listdir(ok)) == ["a.csv"]


def test_check_output_leaves_no_parent_folders_behind(tmp_path):
    from spinekit.core.results import check_output

    check_output(str(tmp_path / "a" / "b" / "c"))
    assert not (tmp_path / "a").exists()


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write a read-only folder")
def test_a_read_only_folder_is_x009(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(SpinekitError) as e:
            OutputFolder(ro)
        assert "read-only" in str(e.value)
    finally:
        ro.chmod(0o755)


def test_a_failed_run_without_a_model_can_be_written_again(tmp_path):
    """A run whose model did not load leaves a manifest saying spinekit wrote it, so the next
    attempt (a resumed batch) may replace it (it was X009 for ever)."""
    from spinekit.core.study import write_failure

    err = SpinekitError(Diagnostic("m.xml", 0, "X001", "cannot read file"))
    out = tmp_path / "run"
    for _ in range(2):
        write_failure(str(out), err, criterion="polynomial", solver="rigid", model="m.xml", task="t.xml")
    assert os.listdir(out) == ["manifest.json"]
