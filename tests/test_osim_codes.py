"""OpenSim export/import diagnostic codes no other test reaches (docs/opensim.md, "Codes"):
E829, W833, W834, W836 (to-osim) and W847, W849, W850, W851, W852, W853 (import-osim).

Each test writes the smallest input that triggers its code — a spinekit model XML or a
hand-written ``.osim`` in ``tmp_path`` — and checks (a) the code, its severity and its
FILE:LINE, (b) a key phrase of the documented meaning, (c) that the documented effect happened
(something renamed, left out, driven, read, or nothing written). Most tests also check that the
same input without the trigger does not give the code. Only the optional W833 check runs
OpenSim (skipped when the ``opensim`` package cannot be imported, as in tests/test_osim.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from spinekit.cli.main import main
from spinekit.core.errors import SpinekitError
from spinekit.core.xmlio import load_model
from spinekit.plugins.exporters.osim import export_osim
from spinekit.plugins.exporters.osim_import import import_osim

try:
    import opensim
except Exception:  # noqa: BLE001 - any import failure means "no OpenSim here"
    opensim = None

needs_opensim = pytest.mark.skipif(opensim is None, reason="the opensim package is not importable")


def _line(text: str, needle: str) -> int:
    """1-based line of the first occurrence of ``needle`` in ``text``."""
    assert needle in text, needle
    return text[:text.index(needle)].count("\n") + 1


def _only(diags, code):
    """The diagnostics with ``code`` (at least one)."""
    got = [d for d in diags if d.code == code]
    assert got, f"no {code} in {[str(d) for d in diags]}"
    return got


# ----------------------------------------------------------------------------- spinekit side

_BODY = '<body name="{n}" mass="1" inertia="0.01 0.01 0.01 0 0 0"{extra}>{inner}</body>'


def _sk(body_and_rest: str) -> str:
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<model name="t" schema-version="1">\n'
            '<units length="m" angle="rad"/>\n' + body_and_rest + "\n</model>\n")


def _body(n, extra="", inner=""):
    return _BODY.format(n=n, extra=extra, inner=inner)


def _export(tmp_path, xml: str, name="m", **options):
    """(model path, .osim path, warnings, .osim text)."""
    src = tmp_path / f"{name}.xml"
    src.write_text(xml)
    out = tmp_path / f"{name}.osim"
    warnings = export_osim(load_model(src), out, **options)
    return src, out, warnings, out.read_text(encoding="utf-8")


def _w833_xml(ty: str) -> str:
    return _sk(_body("a", f' pos="0 {ty} 0"') + "\n"
               '<joint name="j" type="revolute" parent="ground" child="a"/>')


def test_w833_constrained_measure_off_zero_in_neutral_posture(tmp_path, capsys):
    """A body whose `pos` puts it 5 mm off its revolute joint (ty constrained, not zero)."""
    xml = _w833_xml("0.005")
    src, out, warnings, text = _export(tmp_path, xml)
    (w,) = _only(warnings, "W833")
    assert w.severity == "warning"
    assert (w.file, w.line) == (str(src), _line(xml, '<joint name="j"'))
    assert "joint 'j' (revolute)" in w.message and "constrained measure(s) ty are not zero" in w.message
    assert "OpenSim's default pose" in w.message
    # the output is written, and the offset cannot be in it: the PinJoint has only rz, so the
    # file's default pose (read back) has the body on its joint, not 5 mm up
    assert "<PinJoint" in text and "j_rz" in text and "j_ty" not in text
    back, _ = import_osim(out)
    assert back.body("a").pos is None or np.allclose(back.body("a").pos, 0.0, atol=1e-12)
    # CLI: warning on stderr as FILE:LINE: W833, exit 0, file written
    cli_out = tmp_path / "cli.osim"
    assert main(["to-osim", str(src), "-o", str(cli_out)]) == 0
    err = capsys.readouterr().err
    assert f"{src}:{w.line}: W833: joint 'j'" in err and cli_out.is_file()
    # control: on the joint, no W833
    _, _, warnings0, _ = _export(tmp_path, _w833_xml("0"), name="on_joint")
    assert not [d for d in warnings0 if d.code == "W833"]


@needs_opensim
def test_w833_opensim_default_pose_differs(tmp_path):
    """What W833 warns of: OpenSim puts the body on the joint (ty = 0), not at spinekit's `pos`."""
    _, out, _, _ = _export(tmp_path, _w833_xml("0.005"))
    m = opensim.Model(str(out))
    s = m.initSystem()
    m.realizePosition(s)
    p = m.getBodySet().get("a").getTransformInGround(s).p()
    assert abs(p.get(1)) < 1e-12  # spinekit's neutral posture has 0.005


def _w834_xml(measure: str) -> str:
    return _sk(_body("a", inner='<point name="p" pos="0 0 0"/>') + "\n"
               + _body("b", inner='<point name="p" pos="0 0.1 0"/>') + "\n"
               '<joint name="w" type="weld" parent="ground" child="a"/>\n'
               '<joint name="j" type="revolute" parent="a" child="b"/>\n'
               '<spring name="s" from="a.p" to="b.p" stiffness="1" rest-length="0.1"/>\n'
               f'<torsional-spring name="t" joint="j" measure="{measure}" stiffness="3" rest="0"/>')


def test_w834_torsional_spring_on_constrained_measure(tmp_path):
    xml = _w834_xml("rx")  # a revolute joint constrains rx
    src, _, warnings, text = _export(tmp_path, xml)
    (w,) = _only(warnings, "W834")
    assert w.severity == "warning" and (w.file, w.line) == (str(src), _line(xml, "<torsional-spring"))
    assert "torsional spring 't'" in w.message and "a measure the joint constrains (j.rx)" in w.message
    assert "no OpenSim coordinate: left out" in w.message
    # left out; the rest of the forces are written
    assert "SpringGeneralizedForce" not in text and '<PointToPointSpring name="s">' in text
    # control: on the revolute's own rz it is written
    _, _, warnings0, text0 = _export(tmp_path, _w834_xml("rz"), name="free")
    assert not [d for d in warnings0 if d.code == "W834"]
    assert '<SpringGeneralizedForce name="t">' in text0 and "<coordinate>j_rz</coordinate>" in text0


def test_w834_torsional_spring_on_loop_closing_joint(tmp_path):
    """A free measure (rz) of a spherical loop-closing joint, exported with --loops constraints:
    the joint becomes a PointConstraint and has no coordinate for the spring."""
    xml = _sk('<ground><frame name="g" origin="0 -0.3 0"/></ground>\n'
              + _body("a", inner='<frame name="f" origin="0 -0.1 0"/>') + "\n"
              + _body("b", inner='<frame name="f" origin="0 0.1 0"/><frame name="g" origin="0 -0.1 0"/>') + "\n"
              '<joint name="j1" type="revolute" parent="ground" child="a"/>\n'
              '<joint name="j2" type="revolute" parent="a.f" child="b.f"/>\n'
              '<joint name="j3" type="spherical" parent="ground.g" child="b.g" weight="10"/>\n'
              '<torsional-spring name="t" joint="j3" measure="rz" stiffness="3" rest="0"/>')
    src, _, warnings, text = _export(tmp_path, xml, loops="constraints")
    (w,) = _only(warnings, "W834")
    assert w.severity == "warning" and (w.file, w.line) == (str(src), _line(xml, "<torsional-spring"))
    assert "acts on a loop-closing joint (j3.rz)" in w.message and "left out" in w.message
    assert '<PointConstraint name="j3">' in text and "SpringGeneralizedForce" not in text


def test_w836_marker_names_collide(tmp_path):
    """Point `b_c` of body `a` and point `c` of body `a_b` are both marker `a_b_c` in OpenSim's
    one MarkerSet: the second is written as `a_b_c_2`."""
    xml = _sk(_body("a", inner='<point name="b_c" pos="0 0.1 0"/>') + "\n"
              + _body("a_b", inner='<point name="c" pos="0 0.2 0"/>') + "\n"
              '<joint name="j" type="weld" parent="ground" child="a"/>\n'
              '<joint name="k" type="weld" parent="a" child="a_b"/>')
    src, out, warnings, text = _export(tmp_path, xml)
    (w,) = _only(warnings, "W836")
    assert w.severity == "warning" and (w.file, w.line) == (str(src), _line(xml, '<point name="c"'))
    assert "point 'a_b_c' shares its name with another element of OpenSim's markerset" in w.message
    assert "written as 'a_b_c_2'" in w.message
    # both markers are written, the first under its name, the second renamed, each on its body
    assert text.count('<Marker name="a_b_c">') == 1 and text.count('<Marker name="a_b_c_2">') == 1
    first = text[text.index('<Marker name="a_b_c">'):]
    second = text[text.index('<Marker name="a_b_c_2">'):]
    assert first[:first.index("</Marker>")].count("/bodyset/a<") == 1
    assert second[:second.index("</Marker>")].count("/bodyset/a_b<") == 1


def test_w836_force_names_collide(tmp_path):
    """A spring and a load may share a name in spinekit, not in OpenSim's ForceSet."""
    xml = _sk(_body("a", inner='<point name="p" pos="0 0 0"/>') + "\n"
              + _body("b", inner='<point name="p" pos="0 0.1 0"/>') + "\n"
              '<joint name="j" type="weld" parent="ground" child="a"/>\n'
              '<joint name="k" type="revolute" parent="a" child="b"/>\n'
              '<spring name="x" from="a.p" to="b.p" stiffness="1"/>\n'
              '<load name="x" body="b" at="0 0 0" force="0 -1 0"/>')
    src, _, warnings, text = _export(tmp_path, xml)
    (w,) = _only(warnings, "W836")
    assert w.severity == "warning" and (w.file, w.line) == (str(src), _line(xml, '<load name="x"'))
    assert "load 'x' shares its name" in w.message and "forceset: written as 'x_2'" in w.message
    assert '<PointToPointSpring name="x">' in text and '<PrescribedForce name="x_2">' in text
    # control: distinct names, no W836
    _, _, warnings0, _ = _export(tmp_path, xml.replace('<load name="x"', '<load name="y"'), name="distinct")
    assert not [d for d in warnings0 if d.code == "W836"]


# ----------------------------------------------------------------------------- OpenSim side

_OB = '<Body name="{n}"><mass>1</mass><mass_center>0 0 0</mass_center><inertia>0.01 0.01 0.01 0 0 0</inertia>{inner}</Body>'


def _ob(n, inner=""):
    return _OB.format(n=n, inner=inner)


def _osim(bodies="", joints="", forces="", markers="", version="40000") -> str:
    """An OpenSim 4 model, one element per line (so that lines can be checked)."""
    return (f'<?xml version="1.0"?>\n<OpenSimDocument Version="{version}">\n<Model name="x">\n<Ground name="ground"/>\n'
            f'<BodySet name="bodyset"><objects>\n{bodies}\n</objects></BodySet>\n'
            f'<JointSet name="jointset"><objects>\n{joints}\n</objects></JointSet>\n'
            f'<ForceSet name="forceset"><objects>\n{forces}\n</objects></ForceSet>\n'
            f'<MarkerSet name="markerset"><objects>\n{markers}\n</objects></MarkerSet>\n'
            '</Model>\n</OpenSimDocument>\n')


def _pin(name, parent, child, coords='<Coordinate name="q"/>'):
    return (f'<PinJoint name="{name}"><socket_parent_frame>{parent}</socket_parent_frame>'
            f'<socket_child_frame>{child}</socket_child_frame><coordinates>{coords}</coordinates></PinJoint>')


def _pp(name, frame, loc):
    return (f'<PathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame>'
            f'<location>{loc}</location></PathPoint>\n')


def _muscle(name, points, force="100", extra=""):
    return (f'<Thelen2003Muscle name="{name}">{extra}<GeometryPath name="path"><PathPointSet><objects>\n{points}'
            f'</objects></PathPointSet></GeometryPath><max_isometric_force>{force}</max_isometric_force>'
            '</Thelen2003Muscle>')


#: bodies a (pin j1 to ground, coordinate q1) and b (pin j2 to a, coordinate q2)
_AB = _ob("a") + "\n" + _ob("b")
_PINS = (_pin("j1", "/ground", "/bodyset/a", '<Coordinate name="q1"/>') + "\n"
         + _pin("j2", "/bodyset/a", "/bodyset/b", '<Coordinate name="q2"/>'))


def _import(tmp_path, text, name="m"):
    path = tmp_path / f"{name}.osim"
    path.write_text(text)
    model, warnings = import_osim(path)
    return path, model, warnings


def test_e829_imported_model_fails_spinekit_validation(tmp_path, capsys):
    """A BushingForce with a negative stiffness imports as a law spinekit refuses (M215): the
    importer does not mend it, so the import stops with E829 carrying M215."""
    text = _osim(_AB, _PINS, '<BushingForce name="neg"><socket_frame1>/ground</socket_frame1>'
                 '<socket_frame2>/bodyset/a</socket_frame2><rotational_stiffness>-1 2 3</rotational_stiffness>'
                 '<translational_stiffness>10 20 30</translational_stiffness></BushingForce>')
    path = tmp_path / "neg.osim"
    path.write_text(text)
    with pytest.raises(SpinekitError) as exc:
        import_osim(path)
    (d,) = exc.value.diagnostics
    assert (d.code, d.severity, d.file, d.line) == ("E829", "error", str(path), 0)
    assert "the imported model fails spinekit validation: M215:" in d.message and "'neg'" in d.message
    # CLI: exit 1, the diagnostic on stderr, nothing written
    out = tmp_path / "neg.xml"
    assert main(["import-osim", str(path), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"{path}:0: E829: the imported model fails spinekit validation: M215" in err
    assert "Traceback" not in err and not out.exists()
    # control: a positive stiffness imports (and the CLI writes the model)
    path.write_text(text.replace("-1 2 3", "1 2 3"))
    assert main(["import-osim", str(path), "-o", str(out), "-q"]) == 0 and out.is_file()


def test_e829_carries_the_validation_code_m209(tmp_path):
    """Another unmended case: a muscle whose two points (on two bodies) coincide in the default
    pose, a zero-length segment (M209)."""
    text = _osim(_AB, _PINS, _muscle("z", _pp("p1", "/bodyset/a", "0 0 0") + _pp("p2", "/bodyset/b", "0 0 0")))
    path = tmp_path / "zero.osim"
    path.write_text(text)
    with pytest.raises(SpinekitError) as exc:
        import_osim(path)
    assert [(d.code, d.severity) for d in exc.value.diagnostics] == [("E829", "error")]
    assert "fails spinekit validation: M209: muscle 'z'" in exc.value.diagnostics[0].message


def test_w847_coordinate_prescribed_by_a_function_of_time(tmp_path):
    """prescribed_function q(t) = 2t + 0.3: driven at q(0) = 0.3 (not the default 0.9), reaction on."""
    coord = ('<Coordinate name="q"><default_value>0.9</default_value><prescribed>{p}</prescribed>'
             '<prescribed_function><LinearFunction><coefficients>2 0.3</coefficients></LinearFunction>'
             '</prescribed_function></Coordinate>')
    text = _osim(_ob("a"), _pin("j", "/ground", "/bodyset/a", coord.format(p="true")))
    path, model, warnings = _import(tmp_path, text)
    (w,) = _only(warnings, "W847")
    assert (w.severity, w.file, w.line) == ("warning", str(path), _line(text, '<Coordinate name="q">'))
    assert "coordinate 'q' is prescribed by a function of time" in w.message
    assert "driven at its value at t = 0 (0.3) with the reaction on" in w.message
    rz = model.joint("j").measure_map["rz"]
    assert rz.role == "driven" and rz.driver.param("value")[0] == pytest.approx(0.3) and rz.reaction
    # control: not prescribed — no W847, driven at the default value, reaction off
    _, model0, warnings0 = _import(tmp_path, text.replace("<prescribed>true", "<prescribed>false"), "free")
    assert not [d for d in warnings0 if d.code == "W847"]
    rz0 = model0.joint("j").measure_map["rz"]
    assert rz0.driver.param("value")[0] == pytest.approx(0.9) and not rz0.reaction


def _coupled_joint(k_trans="0.5"):
    ta = ('<TransformAxis name="{n}"><coordinates>{c}</coordinates><axis>{a}</axis><LinearFunction '
          'name="function"><coefficients>{k} 0</coefficients></LinearFunction></TransformAxis>')
    return ('<CustomJoint name="c"><socket_parent_frame>/ground</socket_parent_frame>'
            '<socket_child_frame>/bodyset/a</socket_child_frame><coordinates><Coordinate name="q">'
            '<default_value>0.2</default_value></Coordinate></coordinates><SpatialTransform>\n'
            + ta.format(n="rotation1", c="q", a="0 0 1", k="1") + "\n"
            + ta.format(n="translation1", c="q", a="1 0 0", k=k_trans) + "\n"
            '</SpatialTransform></CustomJoint>')


def test_w847_coordinate_moves_several_measures(tmp_path):
    """q rotates about z and translates along x (0.5 q): rz is q's own measure; tx is driven at
    its default value 0.5·0.2 = 0.1 with the reaction on."""
    text = _osim(_ob("a"), _coupled_joint())
    path, model, warnings = _import(tmp_path, text)
    (w,) = _only(warnings, "W847")
    assert (w.severity, w.file, w.line) == ("warning", str(path), _line(text, '<TransformAxis name="translation1"'))
    assert "joint 'c': coordinate 'q' also moves measure(s) other than its own" in w.message
    assert "driven at their default values with the reaction on" in w.message
    mm = model.joint("c").measure_map
    assert mm["rz"].driver.param("value")[0] == pytest.approx(0.2) and not mm["rz"].reaction
    assert mm["tx"].role == "driven" and mm["tx"].driver.param("value")[0] == pytest.approx(0.1)
    assert mm["tx"].reaction


# W849: (force element, key phrase, effect on the imported model)
_BUSH = ('<BushingForce name="bu"><socket_frame1>/ground</socket_frame1><socket_frame2>/bodyset/a</socket_frame2>'
         '<rotational_stiffness>1 2 3</rotational_stiffness><translational_stiffness>10 20 30</translational_stiffness>'
         '{extra}</BushingForce>')
_W849 = {
    "unknown_force": ('<CoordinateActuator name="act"><coordinate>q1</coordinate></CoordinateActuator>',
                      "force <CoordinateActuator> 'act' has no spinekit equivalent: left out",
                      lambda m: not m.muscles and not m.elastic_elements and not m.loads),
    "bushing_damping": (_BUSH.format(extra="<rotational_damping>0.5 0 0</rotational_damping>"),
                        "BushingForce 'bu': damping is ignored (spinekit bushings are elastic)",
                        lambda m: [b.name for b in m.bushings] == ["bu"] and len(m.bushings[0].laws) == 6),
    "disabled_muscle": (_muscle("off", _pp("p1", "/ground", "0 0 0") + _pp("p2", "/bodyset/b", "0 0.1 0"),
                                extra="<appliesForce>false</appliesForce>"),
                        "muscle 'off' is disabled in OpenSim: imported as an active muscle",
                        lambda m: [mu.name for mu in m.muscles] == ["off"] and m.muscles[0].strength == 100),
    "viscosity": ('<SpringGeneralizedForce name="sg"><coordinate>q2</coordinate><stiffness>2</stiffness>'
                  '<viscosity>0.1</viscosity></SpringGeneralizedForce>',
                  "SpringGeneralizedForce 'sg': viscosity is ignored",
                  lambda m: [(t.name, t.joint, t.measure, t.stiffness) for t in m.torsional_springs]
                  == [("sg", "j2", "rz", 2.0)]),
    "load_on_ground": ('<PrescribedForce name="pf"><socket_frame>/ground</socket_frame><FunctionSet '
                       'name="forceFunctions"><objects><Constant><value>1</value></Constant><Constant><value>0'
                       '</value></Constant><Constant><value>0</value></Constant></objects></FunctionSet>'
                       '</PrescribedForce>',
                       "PrescribedForce 'pf' acts on ground: left out", lambda m: not m.loads),
    "three_point_pathspring": ('<PathSpring name="ps"><GeometryPath name="path"><PathPointSet><objects>\n'
                               + _pp("p1", "/ground", "0 0 0") + _pp("p2", "/bodyset/a", "0 0.1 0")
                               + _pp("p3", "/bodyset/b", "0 0.2 0") + '</objects></PathPointSet></GeometryPath>'
                               '<stiffness>5</stiffness></PathSpring>',
                               "PathSpring 'ps' has 3 path points; spinekit springs are straight between two "
                               "points: left out", lambda m: not m.springs),
}


@pytest.mark.parametrize("case", sorted(_W849))
def test_w849_force_or_part_not_imported(case, tmp_path):
    force, phrase, effect = _W849[case]
    text = _osim(_AB, _PINS, force)
    path, model, warnings = _import(tmp_path, text)
    (w,) = _only(warnings, "W849")
    assert (w.severity, w.file, w.line) == ("warning", str(path), _line(text, force.split(">")[0]))
    assert phrase in w.message
    assert effect(model)


def test_w849_controls(tmp_path):
    """Without the part W849 is about, the same elements import silently."""
    for force in (_BUSH.format(extra=""),
                  _muscle("on", _pp("p1", "/ground", "0 0 0") + _pp("p2", "/bodyset/b", "0 0.1 0")),
                  '<SpringGeneralizedForce name="sg"><coordinate>q2</coordinate><stiffness>2</stiffness>'
                  '</SpringGeneralizedForce>'):
        _, _, warnings = _import(tmp_path, _osim(_AB, _PINS, force))
        assert not [d for d in warnings if d.code == "W849"], force


def test_w850_names_changed_to_valid_names(tmp_path):
    """Body `R.ASIS`, body `my body`, joint `j.1`, frame `f.1`, marker `R.ASIS` → valid names,
    with every reference to them following."""
    bodies = (_ob("R.ASIS", '<components><PhysicalOffsetFrame name="f.1"><socket_parent>..</socket_parent>'
                  '<translation>0 0.1 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>'
                  '</components>') + "\n" + _ob("my body"))
    joints = (_pin("j.1", "/ground", "/bodyset/R.ASIS", '<Coordinate name="q1"/>') + "\n"
              + _pin("j2", "/bodyset/R.ASIS/f.1", "/bodyset/my body", '<Coordinate name="q2"/>'))
    marker = ('<Marker name="R.ASIS"><socket_parent_frame>/bodyset/R.ASIS</socket_parent_frame>'
              '<location>0 0.05 0</location></Marker>')
    text = _osim(bodies, joints, markers=marker)
    path, model, warnings = _import(tmp_path, text)
    w850 = _only(warnings, "W850")
    assert all(d.severity == "warning" and d.file == str(path) for d in w850)
    got = {(d.line, d.message) for d in w850}
    expected = {
        (_line(text, '<Body name="R.ASIS"'), "body name 'R.ASIS' is not a valid spinekit name (or is taken): "
         "renamed 'R_ASIS'"),
        (_line(text, '<Body name="my body"'), "body name 'my body' is not a valid spinekit name (or is taken): "
         "renamed 'my_body'"),
        (_line(text, '<PinJoint name="j.1"'), "joint name 'j.1' is not a valid spinekit name (or is taken): "
         "renamed 'j_1'"),
        (_line(text, '<PhysicalOffsetFrame name="f.1"'), "frame name 'f.1' on 'R_ASIS' is not a valid spinekit name (or is "
         "taken): renamed 'f_1'"),
        (_line(text, '<Marker name="R.ASIS"'), "point name 'R.ASIS' on 'R_ASIS' is not a valid spinekit name (or "
         "is taken): renamed 'R_ASIS'"),
    }
    assert got == expected
    # the imported model has the valid names, and the references follow them
    assert [b.name for b in model.bodies] == ["R_ASIS", "my_body"]
    assert [j.name for j in model.joints] == ["j_1", "j2"]
    j1, j2 = model.joints
    assert (j1.parent, j1.child) == ("ground", "R_ASIS")
    assert (j2.parent, j2.parent_frame, j2.child) == ("R_ASIS", "f_1", "my_body")
    assert [f.name for f in model.body("R_ASIS").frames] == ["f_1"]
    assert [(p.name, p.pos) for p in model.body("R_ASIS").points] == [("R_ASIS", (0.0, 0.05, 0.0))]
    # control: valid names pass silently
    clean = text.replace("R.ASIS", "RASIS").replace("my body", "mybody").replace("j.1", "j1").replace("f.1", "f1")
    _, _, warnings0 = _import(tmp_path, clean, "clean")
    assert not [d for d in warnings0 if d.code == "W850"]


def test_w850_name_taken(tmp_path):
    """`a b` would become `a_b`, which the first body has: it is made unique, `a_b_2`."""
    text = _osim(_ob("a_b") + "\n" + _ob("a b"),
                 _pin("j1", "/ground", "/bodyset/a_b", '<Coordinate name="q1"/>') + "\n"
                 + _pin("j2", "/bodyset/a_b", "/bodyset/a b", '<Coordinate name="q2"/>'))
    path, model, warnings = _import(tmp_path, text)
    (w,) = _only(warnings, "W850")
    assert (w.severity, w.line) == ("warning", _line(text, '<Body name="a b"'))
    assert "body name 'a b' is not a valid spinekit name (or is taken): renamed 'a_b_2'" in w.message
    assert [b.name for b in model.bodies] == ["a_b", "a_b_2"] and model.joint("j2").child == "a_b_2"


# W851: (path points, max_isometric_force, key phrase, line needle, imported path length or None)
_W851 = {
    "repeated_point": (_pp("p1", "/ground", "0 0 0") + _pp("p2", "/bodyset/b", "0 0.1 0")
                       + _pp("p3", "/bodyset/b", "0 0.1 0"), "100",
                       "muscle 'mu': path point 'p3' repeats the previous one: left out", '<PathPoint name="p3"', 2),
    "no_strength": (_pp("p1", "/ground", "0 0 0") + _pp("p2", "/bodyset/b", "0 0.1 0"), "0",
                    "muscle 'mu' is left out: its max_isometric_force is not positive", "<Thelen2003Muscle", None),
    "one_body": (_pp("p1", "/bodyset/a", "0 0 0") + _pp("p2", "/bodyset/a", "0 0.1 0"), "100",
                 "muscle 'mu' is left out: all its path points lie on one body", "<Thelen2003Muscle", None),
    "one_point_left": (_pp("p1", "/bodyset/b", "0 0.1 0") + _pp("p2", "/bodyset/b", "0 0.1 0"), "100",
                       "muscle 'mu' is left out: fewer than two path points remain", "<Thelen2003Muscle", None),
}


@pytest.mark.parametrize("case", sorted(_W851))
def test_w851_path_point_or_muscle_left_out(case, tmp_path):
    points, force, phrase, needle, kept = _W851[case]
    text = _osim(_AB, _PINS, _muscle("mu", points, force))
    path, model, warnings = _import(tmp_path, text)
    w = [d for d in _only(warnings, "W851") if phrase in d.message]
    assert len(w) == 1, [str(d) for d in warnings]
    assert (w[0].severity, w[0].file, w[0].line) == ("warning", str(path), _line(text, needle))
    if kept is None:
        assert not model.muscles
    else:
        (mu,) = model.muscles
        assert [(p.body, p.pos) for p in mu.path] == [("ground", (0.0, 0.0, 0.0)), ("b", (0.0, 0.1, 0.0))]


def test_w851_control(tmp_path):
    text = _osim(_AB, _PINS, _muscle("mu", _pp("p1", "/ground", "0 0 0") + _pp("p2", "/bodyset/b", "0 0.1 0")))
    _, model, warnings = _import(tmp_path, text)
    assert not [d for d in warnings if d.code == "W851"] and len(model.muscles[0].path) == 2


def test_w852_coordinate_moves_nothing(tmp_path):
    """A PinJoint with a second coordinate that no axis uses."""
    coords = '<Coordinate name="q"/>\n<Coordinate name="extra"/>'
    text = _osim(_ob("a"), _pin("j", "/ground", "/bodyset/a", coords))
    path, model, warnings = _import(tmp_path, text)
    (w,) = _only(warnings, "W852")
    assert (w.severity, w.file, w.line) == ("warning", str(path), _line(text, '<Coordinate name="extra"'))
    assert "coordinate 'extra' of joint 'j' moves nothing: ignored" in w.message
    # ignored: the joint is the revolute of its one coordinate
    (j,) = model.joints
    assert j.type == "revolute" and [m.name for m in j.measures if m.role != "constrained"] == ["rz"]
    _, _, warnings0 = _import(tmp_path, _osim(_ob("a"), _pin("j", "/ground", "/bodyset/a")), "one")
    assert not [d for d in warnings0 if d.code == "W852"]


def test_w852_coordinate_with_only_a_constant_axis(tmp_path):
    """A coordinate whose only TransformAxis has a Constant function moves nothing: W852 too."""
    ta = ('<TransformAxis name="{n}"><coordinates>{c}</coordinates><axis>{a}</axis>{f}</TransformAxis>')
    joint = ('<CustomJoint name="c"><socket_parent_frame>/ground</socket_parent_frame><socket_child_frame>'
             '/bodyset/a</socket_child_frame><coordinates><Coordinate name="q"/><Coordinate name="k"/></coordinates>'
             '<SpatialTransform>\n'
             + ta.format(n="rotation1", c="q", a="0 0 1",
                         f='<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>')
             + "\n" + ta.format(n="rotation2", c="k", a="1 0 0", f='<Constant name="function"><value>0.1</value>'
                                '</Constant>') + "\n</SpatialTransform></CustomJoint>")
    _, model, warnings = _import(tmp_path, _osim(_ob("a"), joint))
    assert model.joint("c").type == "revolute"  # k indeed moves nothing
    assert any(d.code == "W852" and "'k'" in d.message for d in warnings)


def test_w853_newer_version_read_as_40000(tmp_path, capsys):
    text = _osim(_ob("a"), _pin("j", "/ground", "/bodyset/a", '<Coordinate name="q"><default_value>0.4'
                                '</default_value></Coordinate>'), version="50000")
    path, model, warnings = _import(tmp_path, text)
    (w,) = _only(warnings, "W853")
    assert (w.severity, w.file, w.line) == ("warning", str(path), _line(text, "<OpenSimDocument"))
    assert "OpenSim file version 50000 is newer than spinekit knows; reading it as format 40000" in w.message
    # read with the 4.x layout: the JointSet's PinJoint is the body's joint (a 3.x reading would find
    # no joint and give the body a free joint, W855)
    assert [w.code for w in warnings] == ["W853", "W856"]  # W856: coordinate 'q' is now j.rz
    (j,) = model.joints
    assert (j.name, j.type, j.parent, j.child) == ("j", "revolute", "ground", "a")
    assert j.measure_map["rz"].driver.param("value")[0] == pytest.approx(0.4)
    # CLI: the model is written
    out = tmp_path / "new.xml"
    assert main(["import-osim", str(path), "-o", str(out)]) == 0
    assert f"{path}:{w.line}: W853: " in capsys.readouterr().err and load_model(out).joint("j").type == "revolute"
    # a later 4.x number is read without W853; 40000 as well
    for version in ("40000", "40600"):
        _, _, warnings0 = _import(tmp_path, text.replace('Version="50000"', f'Version="{version}"'), version)
        assert not [d for d in warnings0 if d.code == "W853"], version


@pytest.mark.parametrize("mass, says", [("nan", "<mass>: numbers must be finite"),
                                         ("heavy", "<mass>: 'heavy' is not a list of numbers")])
def test_e827_a_mass_that_is_not_a_number_is_said_once(mass, says, tmp_path, capsys):
    """<mass>nan</mass> was E827 twice: 'numbers must be finite' and 'has no <mass>'."""
    body = _OB.format(n="a", inner="").replace("<mass>1</mass>", f"<mass>{mass}</mass>")
    text = _osim(body, _pin("j", "/ground", "/bodyset/a", '<Coordinate name="q"/>'))
    path = tmp_path / "m.osim"
    path.write_text(text)
    assert main(["import-osim", str(path), "-o", str(tmp_path / "m.xml")]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if "E827" in ln]
    assert err == [f"{path}:{_line(text, '<mass>')}: E827: {says}"], err


@pytest.mark.parametrize("mass, says", [(None, "body 'a' has no <mass>"), ("-10", "body 'a': <mass> -10 kg is negative")])
def test_e827_a_body_without_mass_or_with_a_negative_one(mass, says, tmp_path, capsys):
    """OpenSim refuses a body without <mass> or with a negative one (Body::getMassProperties);
    both were imported as massless (W841, 1e-6 kg: an 8 kg thigh gone from the total). A mass of
    0, which OpenSim takes, is still W841."""
    body = _OB.format(n="a", inner="")
    body = body.replace("<mass>1</mass>", "" if mass is None else f"<mass>{mass}</mass>")
    text = _osim(body, _pin("j", "/ground", "/bodyset/a", '<Coordinate name="q"/>'))
    path = tmp_path / "m.osim"
    path.write_text(text)
    out = tmp_path / "m.xml"
    assert main(["import-osim", str(path), "-o", str(out)]) == 1
    assert f"{path}:{_line(text, '<Body name=')}: E827: {says}" in capsys.readouterr().err
    assert not out.exists()
    zero = tmp_path / "zero.osim"
    zero.write_text(text.replace("<Body name=\"a\">", "<Body name=\"a\"><mass>0</mass>", 1) if mass is None
                    else text.replace(f"<mass>{mass}</mass>", "<mass>0</mass>"))
    _, warnings = import_osim(str(zero))
    assert [w.code for w in warnings if w.code == "W841"] == ["W841"]


def test_w856_opensim_names_a_user_relies_on(tmp_path):
    """Another tool's coordinate names (not to-osim's JOINT_rz) are said once, W856, with their
    joints; its marker names are kept as written (a marker 'a_tip' on body 'a' lost its 'a_':
    the prefix is stripped only in a file spinekit's to-osim wrote, whose credits say so)."""
    marker = ('<Marker name="a_tip"><socket_parent_frame>/bodyset/a</socket_parent_frame>'
              '<location>0 0.1 0</location></Marker>')
    text = _osim(_ob("a"), _pin("j", "/ground", "/bodyset/a", '<Coordinate name="elbow_flex"/>'), markers=marker)
    path, model, warnings = _import(tmp_path, text)
    (w,) = _only(warnings, "W856")
    assert w.line == _line(text, '<Coordinate name="elbow_flex"')
    assert "1 OpenSim coordinate name(s) are not kept: elbow_flex (joint j)" in w.message
    assert [p.name for p in model.body("a").points] == ["a_tip"]
    ours = text.replace('<Coordinate name="elbow_flex"/>', '<Coordinate name="j_rz"/>').replace(
        '<Model name="x">', '<Model name="x"><credits>Exported by spinekit from m.xml.</credits>', 1)
    assert "Exported by spinekit" in ours
    _, model2, warnings2 = _import(tmp_path, ours)
    assert "W856" not in [w.code for w in warnings2] and [p.name for p in model2.body("a").points] == ["tip"]
