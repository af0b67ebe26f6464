"""Equilibrium assembly C·f = d and inverse dynamics without muscles."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from spinekit.core import drivers as drv
from spinekit.core import kinematics as K
from spinekit.core.dynamics import (assemble, equation_names, gravity_forces, inertial_forces,
                                    inverse_dynamics, inverse_dynamics_series, known_forces,
                                    reaction_columns)
from spinekit.core.errors import SpinekitError
from spinekit.core.model import (JOINT_CONSTRAINS, MEASURES, Body, Frame, Ground, Joint, Load,
                                 MeasureSpec, Model, Muscle, PathPoint)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _joint(name, jtype, parent, child, pf="", cf="", driven=None, fdk=(), motors=()):
    driven = driven or {}
    specs = []
    for m in MEASURES:
        if m in JOINT_CONSTRAINS[jtype]:
            specs.append(MeasureSpec(m, "constrained", reaction=True))
        elif m in driven:
            specs.append(MeasureSpec(m, "driven", driver=driven[m], reaction=m in motors))
        elif m in fdk:
            specs.append(MeasureSpec(m, "fdk"))
        else:
            specs.append(MeasureSpec(m, "free"))
    return Joint(name, jtype, parent, child, pf, cf, tuple(specs))


def pendulum(mass=1.0, l=0.5, izz=1e-4, motor=True, loads=()):
    dr = drv.ramp(0.0, 1.0, 0.0, math.radians(30), smooth=True)
    return Model("pendulum", (Body("bob", mass, com=(0, -l, 0), inertia=(1e-4, 1e-4, izz, 0, 0, 0)),),
                 (_joint("hinge", "revolute", "ground", "bob", driven={"rz": dr},
                         motors=("rz",) if motor else ()),), loads=tuple(loads))


def fourbar(driver):
    a, b, c, d, th2 = 0.3, 0.8, 0.6, 0.9, 1.0
    A = np.array([a * math.cos(th2), a * math.sin(th2)])
    D = np.array([d, 0.0]) - A
    L = np.linalg.norm(D)
    x = (L * L + b * b - c * c) / (2 * L)
    y = math.sqrt(b * b - x * x)
    u = D / L
    B = A + x * u + y * np.array([-u[1], u[0]])
    th3, th4 = math.atan2(*(B - A)[::-1]), math.atan2(B[1], B[0] - d)
    bodies = (Body("crank", 1.0, com=(a / 2, 0, 0), inertia=(0.001, 0.01, 0.01, 0, 0, 0), pos=(0, 0, 0),
                   orientation=(th2, 0, 0), frames=(Frame("tip", (a, 0, 0)),)),
              Body("coupler", 2.0, com=(b / 2, 0.02, 0), inertia=(0.002, 0.1, 0.1, 0, 0, 0),
                   pos=(A[0], A[1], 0), orientation=(th3, 0, 0), frames=(Frame("tip", (b, 0, 0)),)),
              Body("rocker", 1.5, com=(c / 2, 0, 0), inertia=(0.001, 0.05, 0.05, 0, 0, 0), pos=(d, 0, 0),
                   orientation=(th4, 0, 0), frames=(Frame("tip", (c, 0, 0)),)))
    joints = (_joint("J1", "revolute", "ground", "crank", "O2", "", {"rz": driver}, motors=("rz",)),
              _joint("J2", "revolute", "crank", "coupler", "tip", ""),
              _joint("J3", "revolute", "coupler", "rocker", "tip", "tip"),
              _joint("J4", "revolute", "ground", "rocker", "O4", ""))
    muscles = (Muscle("m", 100.0, (PathPoint("ground", (0.2, 0.8, 0.0)), PathPoint("coupler", (0.4, 0.05, 0.0)))),)
    return Model("fb", bodies, joints, ground=Ground(frames=(Frame("O2"), Frame("O4", (d, 0, 0)))),
                 muscles=muscles)


def test_pendulum_moment_matches_closed_form():
    m, l, izz = 1.3, 0.5, 2e-3
    model = pendulum(m, l, izz)
    dr = model.joint("hinge").measure_map["rz"].driver
    for t in (0.0, 0.3, 0.5, 0.8, 1.0):
        st = K.solve_frame(model, t)
        th, w, a = drv.evaluate(dr, t)
        res = inverse_dynamics(model, st, motors=None)
        expected = (m * l * l + izz) * a + m * 9.81 * l * math.sin(th)
        assert res.motors["hinge.rz"] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        # the hinge force carries weight and centripetal force
        assert res.residual < 1e-9


def test_shipped_pendulum_static_moment():
    path = os.path.join(ROOT, "models", "xml", "examples", "pendulum.xml")
    import spinekit

    model = spinekit.load_model(path)
    st = K.solve_frame(model, 1.0)
    res = inverse_dynamics(model, st, motors=None)
    assert res.motors["hinge.rz"] == pytest.approx(1.0 * 9.81 * 0.5 * math.sin(math.radians(30)), rel=1e-9)


def test_fourbar_reactions_balance_every_body_and_power():
    model = fourbar(drv.cubic([0.0, 0.5, 1.0], [1.0, 2.0, 3.2]))
    for t in (0.2, 0.5, 0.7):
        st = K.solve_frame(model, t)
        res = inverse_dynamics(model, st)
        eq = res.equilibrium
        r = eq.residual(None, res.vector)
        for i, b in enumerate(model.body_names):  # every body in equilibrium
            assert np.max(np.abs(r[6 * i: 6 * i + 6])) < 1e-9, b
        # the out-of-plane reactions circulate in the loop: indeterminate, reported
        assert "J4.tz" in res.indeterminate and "J1.rz" not in res.indeterminate
        assert any(w.code == "K302" for w in res.warnings)
        # power balance: motor power = rate of kinetic + potential energy
        v = st.velocity.reshape(-1)
        dE = v @ (inertial_forces(model, st) - gravity_forces(model, st.poses)).reshape(-1)
        assert res.motors["J1.rz"] * st.rate("J1", "rz") == pytest.approx(dE, rel=1e-8, abs=1e-10)


def test_virtual_work_of_reactions_and_muscles():
    """f·(J v) = (Jᵀ f)·v with J v computed independently as the finite-difference rate of
    the measures (and muscle lengths) along v."""
    model = fourbar(drv.constant(1.0))
    rng = np.random.default_rng(0)
    st = K.solve_frame(model, 0.0)
    eq = assemble(model, st)
    kin = K.system(model)
    rj = [kin.joint_index[n.split(".")[0]] for n in eq.reaction_names]
    rm = [MEASURES.index(n.split(".")[1]) for n in eq.reaction_names]
    from spinekit.core.paths import muscle_lengths

    h = 1e-6
    for _ in range(5):
        v = rng.normal(size=18)
        f = rng.normal(size=len(eq.reaction_names))
        pp, pm = K.retract(st.poses, h * v), K.retract(st.poses, -h * v)
        mdot = (kin.geometry(pp.r, pp.R)[0] - kin.geometry(pm.r, pm.R)[0]) / (2 * h)
        Jv = mdot[rj, rm]
        assert f @ Jv == pytest.approx((eq.C_reaction @ f) @ v, rel=1e-7, abs=1e-9)
        T = rng.uniform(0, 100, size=1)
        Ldot = (muscle_lengths(model, pp) - muscle_lengths(model, pm)) / (2 * h)
        assert T @ Ldot == pytest.approx(-(eq.C_muscle @ T) @ v, rel=1e-7, abs=1e-9)


def test_names_shapes_and_kinds():
    model = fourbar(drv.constant(1.0))
    st = K.solve_frame(model)
    eq = assemble(model, st)
    assert eq.C_muscle.shape == (18, 1) and eq.C_reaction.shape == (18, 21) and eq.d.shape == (18,)
    assert eq.equation_names[:6] == tuple(f"crank.{e}" for e in ("Fx", "Fy", "Fz", "Mx", "My", "Mz"))
    assert eq.equation_names == equation_names(model)
    assert eq.reaction_names[:6] == ("J1.tx", "J1.ty", "J1.tz", "J1.rz", "J1.rx", "J1.ry")
    assert eq.reaction_kinds[3] == "motor" and eq.reaction_kinds.count("motor") == 1
    assert eq.muscle_names == ("m",) and eq.strengths[0] == 100.0
    assert eq.C.shape == (18, 22) and eq.unknown_names[0] == "m"
    C, names, kinds = reaction_columns(model, st, motors="none")
    assert C.shape == (18, 20) and "J1.rz" not in names
    assert assemble(model, st, muscles=False).C_muscle.shape == (18, 0)


def test_loads_and_elastic_forces_enter_d():
    m, l = 1.0, 0.5
    push = Load("push", "bob", point=(0.0, -l, 0.0), force=(2.0, 0.0, 0.0))
    model = pendulum(m, l, loads=(push,))
    st = K.solve_frame(model, 1.0)  # 30°, at rest
    base = inverse_dynamics(pendulum(m, l), st).motors["hinge.rz"]
    th = math.radians(30)
    with_load = inverse_dynamics(model, st).motors["hinge.rz"]
    # a horizontal push at the bob (lever l cos θ) is resisted by the motor
    assert with_load == pytest.approx(base - 2.0 * l * math.cos(th), rel=1e-10)
    # the same load as a task load, in body axes
    body_push = Load("p", "bob", point=(0.0, -l, 0.0),
                     force=tuple(st.poses.R[0].T @ np.array([2.0, 0.0, 0.0])), frame="body")
    assert inverse_dynamics(pendulum(m, l), st, extra_loads=(body_push,)).motors["hinge.rz"] == \
        pytest.approx(with_load, rel=1e-10)
    # elastic generalized force: a pure moment about z of 0.7 N·m on the bob
    q = np.zeros(6)
    q[5] = 0.7
    assert inverse_dynamics(pendulum(m, l), st, elastic=q).motors["hinge.rz"] == pytest.approx(base - 0.7)
    assert inverse_dynamics(pendulum(m, l), st, elastic=lambda mdl, s: q).motors["hinge.rz"] == \
        pytest.approx(base - 0.7)
    kf = known_forces(pendulum(m, l), st, elastic=q)
    assert kf[5] == pytest.approx(-m * 9.81 * l * math.sin(th) + 0.7)


def test_unbalanced_degree_of_freedom_raises_r501_with_body_equation():
    model = pendulum(motor=False)
    st = K.solve_frame(model, 1.0)
    with pytest.raises(SpinekitError) as ei:
        inverse_dynamics(model, st, motors=None)
    d = ei.value.diagnostics[0]
    assert d.code == "R501" and "bob.Mz" in d.message and "N·m" in d.message
    # with motors on every driven measure it balances
    assert inverse_dynamics(model, st, motors="all").residual < 1e-9


def test_series_helper():
    model = pendulum()
    res = K.solve_series(model, [0.0, 0.5, 1.0])
    out = inverse_dynamics_series(model, res.states)
    assert len(out) == 3 and all("hinge.rz" in r.motors for r in out)


def test_shipped_lumbar_small_fdk_reactions():
    path = os.path.join(ROOT, "models", "xml", "examples", "lumbar_small.xml")
    import spinekit

    model = spinekit.load_model(path)
    st = K.solve_frame(model, 0.0, {"lumbar-flexion": (math.radians(20), 0.0, 0.0)})
    assert st.measure("L4L5", "rz") == pytest.approx(-math.radians(10), abs=1e-12)
    eq = assemble(model, st)
    kinds = dict(zip(eq.reaction_names, eq.reaction_kinds))
    assert kinds["L5S1.tx"] == "fdk" and "L5S1.rz" not in kinds  # spinal rotations: reaction off
    assert eq.C_muscle.shape == (18, 6)
    res = inverse_dynamics(model, st)  # motors on the rotations
    assert res.residual < 1e-8
    # a flexed trunk under the 350 N load needs an extensor moment at L4L5 (+z: extension)
    assert res.motors["L4L5.rz"] > 1.0


def test_a_set_of_motors_is_exactly_those_and_fdk_forces_are_reported_as_motors():
    """``motors=[names]`` puts motors on those driven measures only, whatever their reaction
    flags (the pendulum's hinge.rz has reaction on); a name that is not a driven measure is a
    ValueError. `inverse_dynamics` reports FDK supplementary forces among the motors."""
    import spinekit

    model = pendulum()
    st = K.solve_frame(model, 0.5)
    assert "hinge.rz" in reaction_columns(model, st, motors=None)[1]
    assert "hinge.rz" not in reaction_columns(model, st, motors=[])[1]
    with pytest.raises(ValueError, match="not driven: hinge.tx, nope.rz"):
        reaction_columns(model, st, motors=["nope.rz", "hinge.tx"])
    lumbar = spinekit.load_model(os.path.join(ROOT, "models", "xml", "examples", "lumbar_small.xml"))
    st = K.solve_frame(lumbar, 0.0, {"lumbar-flexion": (math.radians(20), 0.0, 0.0)})
    _, names, kinds = reaction_columns(lumbar, st, motors=["L4L5.rz"])
    motors = [n for n, k in zip(names, kinds) if k == "motor"]
    assert motors == ["L4L5.rz"]
    res = inverse_dynamics(lumbar, st)
    fdk = [n for n, k in zip(res.equilibrium.reaction_names, res.equilibrium.reaction_kinds) if k == "fdk"]
    assert {"L5S1.tx", "L4L5.ty"} <= set(fdk)
    for n in fdk:
        assert res.motors[n] == res.reactions[n]
    assert res.motors["L4L5.ty"] > 300.0  # the trunk's weight and the 350 N load press on L4L5


@pytest.mark.parametrize("smooth", [False, True])  # constant rate; then accelerating too
def test_spinning_body_gyroscopic_and_centripetal_terms_in_closed_form(smooth):
    """A body with products of inertia and an offset COM turned about a fixed tilted axis a
    (rz, rx constant; ry driven) by a six-dof joint with every measure driven: the joint's
    wrench on the body equals Newton–Euler in closed form, ω = θ̇·a, α = θ̈·a:
    F = m(a_c − g), a_c = α×r_c + ω×(ω×r_c); M (about the body origin)
    = I_w·α + ω×(I_w·ω) + r_c × F, I_w = R·I·Rᵀ. The gyroscopic term ω×(I_w·ω) is nonzero
    only because the axis is not principal. Units: kg, m, s, N, N·m."""
    from spinekit.core.results import child_wrench
    from spinekit.core.spatial import rot_zxy

    rz, rx = 0.3, -0.2
    theta = drv.ramp(0.0, 1.0, 0.0, 3.0, smooth=smooth)  # rad, up to 3 rad/s (5.6 with smooth)
    driven = {"tx": drv.constant(0.0), "ty": drv.constant(0.0), "tz": drv.constant(0.0),
              "rz": drv.constant(rz), "rx": drv.constant(rx), "ry": theta}
    m, c = 2.5, np.array([0.04, -0.03, 0.05])
    body = Body("top", m, com=tuple(c), inertia=(0.02, 0.03, 0.025, 0.004, -0.003, 0.006))
    model = Model("spin", (body,), (_joint("J", "six-dof", "ground", "top", driven=driven),))
    for t in (0.3, 0.55):
        st = K.solve_frame(model, t)
        res = inverse_dynamics(model, st, motors="all")
        assert res.residual < 1e-9
        F, M = child_wrench(model, st.poses, "J", [res.reactions[f"J.{q}"] for q in MEASURES])
        R = st.poses.pose("top")[1]
        axis = rot_zxy((rz, rx, 0.0)) @ np.array([0.0, 1.0, 0.0])
        np.testing.assert_allclose(R, rot_zxy((rz, rx, st.measure("J", "ry"))), atol=1e-12)
        w, al = st.rate("J", "ry") * axis, st.accel("J", "ry") * axis
        assert (abs(st.accel("J", "ry")) > 1.0) == smooth
        Iw = R @ body.inertia_matrix @ R.T
        rc = R @ c
        ac = np.cross(al, rc) + np.cross(w, np.cross(w, rc))
        F_ref = m * (ac - np.array([0.0, -9.81, 0.0]))
        M_ref = Iw @ al + np.cross(w, Iw @ w) + np.cross(rc, F_ref)
        assert np.linalg.norm(np.cross(w, Iw @ w)) > 1e-3  # the term this test is about
        np.testing.assert_allclose(F, F_ref, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(M, M_ref, rtol=1e-10, atol=1e-10)
