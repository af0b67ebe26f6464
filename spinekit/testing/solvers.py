"""Conformance suite every solver must pass (a pytest module; needs pytest).

Parametrised over the registry's solvers — the built-ins and every third-party solver installed
through the ``spinekit.solvers`` entry-point group — or only those named in the environment
variable ``SPINEKIT_SOLVERS`` (comma-separated). A plugin author runs it with their package
installed::

    SPINEKIT_SOLVERS=my-solver python -m pytest -p no:cacheprovider --pyargs spinekit.testing.solvers

(spinekit's own tests run it through ``tests/test_solver_conformance.py``.)

Checks: the declared class data; every option, set to another value, is stored under its own
name, shows in ``spec()`` and changes equality and hash, and the spec round-trips; the
constructor only stores its options; on a one-disc column whose answer is known in closed form
(a vertical load in front of the disc, one posterior muscle: muscle force P·e/b, compression
P + P·e/b, no shear, IDP k·F/A) the study's outputs are exact within 1e-6 and the frame is in
equilibrium across the cut through the disc; ``extra`` holds the solved state and the elastic
forces (P707 otherwise); a frame the muscles cannot balance raises R501 naming the equation
and the residual (P·e); the same study gives the same bytes twice, and a run does not depend on
what the solver instance solved before; gravity and a hand-held load (through the model's
``<hand-load-rule>``) on the same column, and a moving frame (a revolute joint turned by a
quintic smooth step, with gravity and the hand-held load) whose muscle force and joint force come
from the rigid-body equations of the one body written out here (moments about the fixed axis:
T·a(θ) + (r_c × m·g)_z + (p_h × m_h·g)_z = (I_zz + m·|r_c|²)·θ̈; force: F = m·a_c − m·g − m_h·g −
T·u), not from any solver (a solver that drops, doubles or mis-signs gravity, hand loads or
inertia fails them).

The column is written here (no model file of the repository is needed). Fixtures to override
when re-using the tests in another module: ``plugin_registry`` (the
:class:`~spinekit.core.registry.Registry` that creates the solvers) and ``plugin_name`` (the
parametrised solver name).
"""

from __future__ import annotations


import numpy as np
import pytest

from spinekit.core.errors import SpinekitError
from spinekit.testing._suite import (check_constructor_only_stores, check_options_round_trip, fixtures,
                                      plugin_names)

#: the column: ground (the inferior vertebra) and V1 on a six-dof disc joint at the origin; the
#: disc's translations are FDK measures held by a bushing (N/m), its rotations driven (reaction off);
#: two vertical muscles 50 mm behind and in front of the disc; no gravity. {load} is the load.
COLUMN = """<model name="column" schema-version="1">
  <units length="m" angle="deg"/>
  <gravity value="0 0 0"/>
  <ground>
    <frame name="disc" origin="0 0 0"/>
    <point name="back" pos="-0.05 -0.1 0"/>
    <point name="front" pos="0.05 -0.1 0"/>
  </ground>
  <body name="V1" mass="1" com="0 0.05 0" inertia="0.001 0.001 0.001 0 0 0">
    <frame name="disc" origin="0 0 0"/>
    <point name="back" pos="-0.05 0.1 0"/>
    <point name="front" pos="0.05 0.1 0"/>
  </body>
  <joint name="J" type="six-dof" parent="ground.disc" child="V1.disc">
    <measure name="tx" role="fdk" tolerance="0.01"/>
    <measure name="ty" role="fdk" tolerance="0.01"/>
    <measure name="tz" role="fdk" tolerance="0.01"/>
    <measure name="rz" role="driven"><constant value="0"/></measure>
    <measure name="rx" role="driven"><constant value="0"/></measure>
    <measure name="ry" role="driven"><constant value="0"/></measure>
  </joint>
  <bushing name="disc_J" joint="J">
    <law measure="tx" stiffness="1e5"/>
    <law measure="ty" stiffness="1.5e6"/>
    <law measure="tz" stiffness="1e5"/>
  </bushing>
  <muscle name="back" strength="1000"><path><point ref="ground.back"/><point ref="V1.back"/></path></muscle>
  {front}
  <load name="P" body="V1" at="{e} 0.05 0" force="0 {force} 0"/>
  <disc joint="J" area="0.0014" idp-factor="1.5"/>
</model>
"""
FRONT = '<muscle name="front" strength="1000"><path><point ref="ground.front"/><point ref="V1.front"/></path></muscle>'
P, E, B = 200.0, 0.02, 0.05  # load N (downward), its offset in front of the disc m, muscle lever m
TASK = '<task name="{name}" frames="1"><posture flexion="0"/>{extra}</task>'

#: gravity (m/s², −y), the vertebra's mass (kg), COM offset in front of the disc (m) and
#: inertia about the COM (kg·m²), the hand-held mass (kg) and its position from ground.disc (m)
G, MASS, COM_X, I_ZZ, HAND, HAND_X, HAND_Y = 9.81, 5.0, 0.01, 0.02, 2.0, 0.3, 0.2
#: the moving column's motion: rz by a quintic smooth step from 0 to ANGLE deg over 1 s
ANGLE = -30.0
_ROTATIONS_HELD = """    <measure name="rz" role="driven"><constant value="0"/></measure>
    <measure name="rx" role="driven"><constant value="0"/></measure>
    <measure name="ry" role="driven"><constant value="0"/></measure>"""
_TRANSLATIONS_FDK = """    <measure name="tx" role="fdk" tolerance="0.01"/>
    <measure name="ty" role="fdk" tolerance="0.01"/>
    <measure name="tz" role="fdk" tolerance="0.01"/>
"""
_BUSHING = COLUMN[COLUMN.index("  <bushing"):COLUMN.index("</bushing>") + len("</bushing>\n")]
#: the column with gravity, a heavier vertebra whose COM is in front of the disc, both muscles,
#: no model load and a hand-load rule putting a hand-held load on V1 (no arms)
GRAVITY_COLUMN = (COLUMN.replace('name="column"', 'name="gravity_column"')
                  .replace('<gravity value="0 0 0"/>', f'<gravity value="0 {-G} 0"/>')
                  .replace('<body name="V1" mass="1" com="0 0.05 0" inertia="0.001 0.001 0.001 0 0 0">',
                           f'<body name="V1" mass="{MASS}" com="{COM_X} 0.05 0" '
                           f'inertia="{I_ZZ} {I_ZZ} {I_ZZ} 0 0 0">')
                  .replace('  <load name="P" body="V1" at="{e} 0.05 0" force="0 {force} 0"/>\n', "")
                  .replace("{front}", FRONT)
                  .replace('<disc joint="J"', '<hand-load-rule reference="ground.disc" bodies="V1"/>\n  <disc joint="J"'))
#: the same vertebra on a revolute joint (no FDK measures, no bushing) turned about z by a smooth step
MOVING_COLUMN = (GRAVITY_COLUMN.replace('name="gravity_column"', 'name="moving_column"')
                 .replace('type="six-dof"', 'type="revolute"')
                 .replace(_TRANSLATIONS_FDK, "")
                 .replace(_ROTATIONS_HELD, f'    <measure name="rz" role="driven"><smooth-step t0="0" t1="1" '
                                           f'from="0" to="{ANGLE:g}"/></measure>')
                 .replace(_BUSHING, ""))
HOLD = f'<hand-load mass="{HAND}" x="{HAND_X}" y="{HAND_Y}" z="0"/>'
#: frames at t = 0 (at rest), 0.25 s (turning and accelerating), 0.5 s (fastest, no angular acceleration)
MOVING_TASK = f'<task name="moving" frames="3" duration="0.5"><posture flexion="0"/>{HOLD}</task>'


def solver_names() -> list[str]:
    """``SPINEKIT_SOLVERS`` (comma-separated) or every solver the registry lists."""
    return plugin_names("solvers", "SPINEKIT_SOLVERS")


plugin_registry, plugin_name, make = fixtures("solvers", "SPINEKIT_SOLVERS")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Paths of the column models and tasks written for this module."""
    import spinekit

    root = tmp_path_factory.mktemp("solver_conformance")
    out = {}
    for name, text in {"column": COLUMN.format(front=FRONT, e=E, force=-P),
                       "no_front": COLUMN.format(front="", e=E, force=P),
                       "gravity_column": GRAVITY_COLUMN, "moving_column": MOVING_COLUMN}.items():
        (root / f"{name}.xml").write_text(text)
        out[name] = spinekit.load_model(str(root / f"{name}.xml"))
    for name, text in {"static": TASK.format(name="static", extra=""),
                       "pushed": TASK.format(name="pushed",
                                             extra='<load name="push" body="V1" at="0 0.05 0" force="30 0 0"/>'),
                       "hold": TASK.format(name="hold", extra=HOLD), "moving": MOVING_TASK}.items():
        (root / f"{name}.xml").write_text(text)
        out[name] = spinekit.load_task(str(root / f"{name}.xml"))
    return out


def study(solver, model, task):
    from spinekit.core.study import run_study

    return run_study(model, task, criterion="polynomial", solver=solver)


def _rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def moving_column_reference(t: float) -> tuple[float, np.ndarray]:
    """(posterior muscle force N, joint force on V1 from ground N (3,), world axes) of the moving
    column at time t, from the one body's equations of motion. The angle is the quintic smooth
    step θ = A·(10τ³ − 15τ⁴ + 6τ⁵) (zero rate and acceleration at both ends, τ = t / 1 s); the
    muscle runs straight from ground.back to V1.back and balances, alone, the moments about the
    joint axis: T·a + (r_c × m·g)_z + (p_h × m_h·g)_z = (I_zz + m·|r_c|²)·θ̈ (planar rotation about a
    fixed axis; the hand-held load acts at the fixed point p_h; a the muscle's moment arm); the
    joint force follows from Newton's law for V1: F + T·u + m·g + m_h·g = m·a_c, a_c = θ̈ ẑ × r_c − θ̇²·r_c."""
    A = np.radians(ANGLE)
    theta = A * (10 * t**3 - 15 * t**4 + 6 * t**5)
    omega = A * (30 * t**2 - 60 * t**3 + 30 * t**4)
    alpha = A * (60 * t - 180 * t**2 + 120 * t**3)
    R = _rz(theta)
    g = np.array([0.0, -G, 0.0])
    r_c = R @ np.array([COM_X, 0.05, 0.0])
    insertion = R @ np.array([-0.05, 0.1, 0.0])
    u = np.array([-0.05, -0.1, 0.0]) - insertion
    u /= np.linalg.norm(u)  # the muscle's pull on V1
    arm = np.cross(insertion, u)[2]
    hand = np.array([HAND_X, HAND_Y, 0.0])
    i_axis = I_ZZ + MASS * (r_c[0] ** 2 + r_c[1] ** 2)
    tension = (i_axis * alpha - np.cross(r_c, MASS * g)[2] - np.cross(hand, HAND * g)[2]) / arm
    a_c = np.cross([0.0, 0.0, alpha], r_c) - omega**2 * r_c
    return tension, MASS * a_c - MASS * g - HAND * g - tension * u


def check_gravity_and_hand_load(solver, files) -> None:
    """The column under its own weight (COM in front of the disc) and a load held in the hands
    through the model's hand-load rule: the posterior muscle balances the moments about the
    disc, T = (m·g·c + m_h·g·x_h) / b; the disc carries the weight, the load and the muscle,
    compression m·g + m_h·g + T, no shear (every force is vertical)."""
    res = study(solver, files["gravity_column"], files["hold"])
    (f,) = res.frames
    assert f.converged
    force = {m: fm for m, fm, _ in f.muscles}
    weight, held = MASS * G, HAND * G
    muscle = (weight * COM_X + held * HAND_X) / B
    assert force["back"] == pytest.approx(muscle, rel=1e-6), "posterior muscle under gravity and a hand load"
    assert force["front"] == pytest.approx(0.0, abs=1e-6 * muscle)
    (jl,) = f.joint_loads
    assert jl.compression == pytest.approx(weight + held + muscle, rel=1e-6), \
        "the disc must carry the body weight, the hand-held load and the muscle"
    assert abs(jl.shear_ap) < 1e-6 * weight and abs(jl.shear_lat) < 1e-6 * weight


def check_moving_frame(solver, files) -> None:
    """Three frames of the moving column (at rest, turning and accelerating, fastest): the
    muscle force and the joint force match `moving_column_reference` within 1e-6."""
    res = study(solver, files["moving_column"], files["moving"])
    assert [f.time for f in res.frames] == pytest.approx([0.0, 0.25, 0.5])
    for f in res.frames:
        assert f.converged
        tension, joint = moving_column_reference(f.time)
        force = {m: fm for m, fm, _ in f.muscles}
        assert force["back"] == pytest.approx(tension, rel=1e-6), f"posterior muscle at t = {f.time:g} s"
        assert force["front"] == pytest.approx(0.0, abs=1e-6 * tension)
        assert f.joint_forces["J"][:3] == pytest.approx(joint, rel=1e-6, abs=1e-6 * np.linalg.norm(joint)), \
            f"joint force at t = {f.time:g} s"


# ----------------------------------------------------------------------------- the suite
def test_declares_protocol_data(make):
    s = make()
    assert s.name and s.kind == "solvers" and isinstance(s.description, str)
    req = type(s).requires
    assert isinstance(req, (str, tuple)) and all(isinstance(r, str) for r in ((req,) if isinstance(req, str) else req))
    keys = type(s).__dict__.get("settings_keys")  # the study settings it reads (None: not declared)
    assert keys is None or (isinstance(keys, frozenset) and all(isinstance(k, str) for k in keys)), keys


def test_declared_settings_are_accepted_and_others_refused(make, files):
    """Every setting a solver declares, and the study's own, get past the study's check of the
    keys (`check_settings`; the values of a solver's own settings are the solver's to check),
    and a key it does not declare is F603 before any frame."""
    from spinekit.core.study import STUDY_SETTINGS, check_settings, solver_settings

    s = make()
    keys = solver_settings(s)
    if keys is None:
        pytest.skip("the solver does not declare the settings it reads")
    study_values = {"stiffness_scale": 1.0, "on_nonconvergence": "warn"}
    given = {k: study_values.get(k) for k in keys | STUDY_SETTINGS}
    assert check_settings(files["column"], given, s).keys() == given.keys()
    with pytest.raises(SpinekitError) as exc:
        check_settings(files["column"], {**given, "no_such_setting_x": 1}, s)
    assert [d.code for d in exc.value.diagnostics] == ["F603"] and "'no_such_setting_x'" in str(exc.value)


def test_spec_round_trip(make, plugin_registry):
    s = make()
    again = plugin_registry.solver(s.spec())
    assert again == s and again.get_params() == s.get_params()


def test_every_option_round_trips_through_spec(make, plugin_registry):
    """Each option set to another value is stored under its own name, shows in spec() and
    changes equality and hash."""
    check_options_round_trip(make, plugin_registry.solver)


def test_constructor_only_stores(make):
    """scikit-learn rule: __init__ stores each option under its own name and does nothing else."""
    check_constructor_only_stores(type(make()))


def test_closed_form_column(make, files):
    res = study(make(), files["column"], files["static"])
    (f,) = res.frames
    assert f.converged
    extra = f.solution.extra
    assert "state" in extra and "elastic" in extra  # what the study reads (P707 otherwise)
    force = {m: fm for m, fm, _ in f.muscles}
    muscle = P * E / B  # the posterior muscle alone balances the moment of the load
    assert force["back"] == pytest.approx(muscle, rel=1e-6) and force["front"] == pytest.approx(0.0, abs=1e-6 * muscle)
    (jl,) = f.joint_loads
    assert jl.compression == pytest.approx(P + muscle, rel=1e-6)
    assert abs(jl.shear_ap) < 1e-6 * P and abs(jl.shear_lat) < 1e-6 * P
    assert jl.idp_mpa == pytest.approx(1.5 * (P + muscle) / 1400e-6 / 1e6, rel=1e-6)
    activity = {m: a for m, _, a in f.muscles}
    assert activity["back"] == pytest.approx(muscle / 1000.0, rel=1e-9)


def test_gravity_and_hand_load_closed_form(make, files):
    check_gravity_and_hand_load(make(), files)


def test_moving_frame_with_inertia_closed_form(make, files):
    check_moving_frame(make(), files)


def test_frame_is_in_equilibrium_across_the_cut(make, files):
    from spinekit.core.cut import transverse_cut

    res = study(make(), files["column"], files["pushed"])  # a shear load too
    cut = transverse_cut(res, "J", 0)
    assert np.max(np.abs(cut.residual)) < 1e-6 * P


def test_unbalanceable_frame_is_r501(make, files):
    """An upward load in front of the disc needs an anterior muscle the model lacks."""
    with pytest.raises(SpinekitError) as e:
        study(make(), files["no_front"], files["static"])
    d = e.value.diagnostics[0]
    assert d.code == "R501" and "V1.Mz" in d.message
    assert f"{P * E:g}" in d.message  # the closest fit leaves the whole moment unbalanced


def test_deterministic_and_independent_runs(make, files):
    from spinekit.core.study import run_files

    def outputs(res):
        return {k: v for k, v in run_files(res).items() if k != "manifest.json"}

    s = make()
    first = outputs(study(s, files["column"], files["static"]))
    study(s, files["column"], files["pushed"])  # something else in between
    assert outputs(study(s, files["column"], files["static"])) == first
    assert outputs(study(make(), files["column"], files["static"])) == first
