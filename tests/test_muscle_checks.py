"""Muscle data checked where it matters: a path segment whose two points meet in a driven posture
(M209 naming the muscle, segment, frame and time, before that frame's recruitment), and a
criterion's ``weight`` checked against the model's muscles before any frame is run (P703 on the
option's source, naming the muscles without the data)."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

from spinekit.cli.main import main
from spinekit.core.errors import SpinekitError

ROOT = os.path.dirname(os.path.dirname(__file__))
SMALL = os.path.join(ROOT, "models", "xml", "examples", "lumbar_small.xml")
STANDING = os.path.join(ROOT, "models", "tasks", "standing.xml")
LINE = re.compile(r"^.+:\d+: [A-Z]\d{3}: .+$")

# the pendulum of models/xml/examples (hinge driven 0 → 30 deg over 1 s), its motor off, and
# two muscles from ground to the bob's point (0, -0.5, 0): m1's origin is where that point is
# at 30 deg (0.5 sin 30°, -0.5 cos 30°), so m1's only segment closes up at the last frame
PENDULUM_MUSCLES = """<?xml version="1.0" encoding="UTF-8"?>
<model name="pendulum_muscle" schema-version="1">
  <units length="m" angle="deg"/>
  <body name="bob" mass="1" com="0 -0.5 0" inertia="1e-4 1e-4 1e-4 0 0 0"/>
  <joint name="hinge" type="revolute" parent="ground" child="bob">
    <measure name="rz" role="driven"><smooth-step t0="0" t1="1" from="0" to="30"/></measure>
  </joint>
  <muscle name="m1" strength="1000">
    <path><point body="ground" pos="0.25 -0.4330127018922193 0"/><point body="bob" pos="0 -0.5 0"/></path>
  </muscle>
  <muscle name="m2" strength="1000">
    <path><point body="ground" pos="-0.3 -0.3 0"/><point body="bob" pos="0 -0.5 0"/></path>
  </muscle>
</model>
"""
FIVE_FRAMES = '<task name="five" frames="5" duration="1">\n  <posture flexion="0"/>\n</task>\n'


@pytest.fixture
def pendulum(tmp_path):
    model, task = tmp_path / "pm.xml", tmp_path / "five.xml"
    model.write_text(PENDULUM_MUSCLES)
    task.write_text(FIVE_FRAMES)
    return str(model), str(task)


def _lines(err: str) -> list[str]:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and "U901" not in err, err
    assert lines and all(LINE.match(ln) for ln in lines), err
    return lines


# ----------------------------------------------------------------------------- 1: degenerate segments


@pytest.mark.parametrize("solver", ["rigid", "fdk"])
def test_segment_closing_up_in_a_driven_posture_is_m209_with_frame_and_time(pendulum, tmp_path, capsys, solver):
    """The neutral posture is fine (validate passes); frame 4 (30 deg) puts m1's two points on
    each other. It used to report 6.56 N along an arbitrary direction, silently."""
    model, task = pendulum
    assert main(["validate", model, task]) == 0
    capsys.readouterr()
    out = tmp_path / "o"
    assert main(["run", model, task, "-o", str(out), "--solver", solver]) == 1
    lines = _lines(capsys.readouterr().err)
    assert len(lines) == 1, lines  # m2 is fine
    assert lines[0].startswith(f"{model}:8: M209: frame 4 (t = 1 s): muscle 'm1': path segment 1 "
                               "(points 1 on 'ground' and 2 on 'bob') is "), lines
    assert "direction of the muscle's pull is undefined" in lines[0]
    # a run that cannot proceed: the failed run's manifest says why, no result files
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "failed" and ": M209: frame 4 (t = 1 s)" in man["diagnostics"][0]
    assert not (out / "muscles.csv").exists()


def test_m209_is_raised_before_that_frames_recruitment(pendulum, monkeypatch):
    from spinekit.core.recruitment import Recruiter
    from spinekit.core.study import run_study
    from spinekit.core.task import load_task
    from spinekit.core.xmlio import load_model

    model = load_model(pendulum[0])
    task = load_task(pendulum[1], model)
    solved = []
    real = Recruiter.solve

    def spy(self, problem):
        solved.append(problem.label)
        return real(self, problem)

    monkeypatch.setattr(Recruiter, "solve", spy)
    with pytest.raises(SpinekitError) as exc:
        run_study(model, task, solver="rigid")
    assert [d.code for d in exc.value.diagnostics] == ["M209"]
    assert exc.value.diagnostics[0].message.startswith("frame 4 (t = 1 s): muscle 'm1': path segment 1 ")
    assert solved == [f"frame {k} (t = {t:g} s)" for k, t in enumerate([0, 0.25, 0.5, 0.75])]


def test_path_geometry_at_a_degenerate_posture_raises_unless_only_lengths_are_asked(pendulum):
    from spinekit.core.kinematics import solve_frame
    from spinekit.core.paths import DegeneratePathError, muscle_lengths, muscle_paths, path_set
    from spinekit.core.xmlio import load_model

    model = load_model(pendulum[0])
    state = solve_frame(model, 1.0, {})
    with pytest.raises(DegeneratePathError) as exc:
        muscle_paths(model, state)
    d = exc.value.diagnostics[0]
    assert (d.code, d.line) == ("M209", 8) and d.message.startswith("muscle 'm1': path segment 1 ")
    assert exc.value.at("frame 9 (t = 2 s)").diagnostics[0].message.startswith("frame 9 (t = 2 s): muscle 'm1'")
    # lengths are defined where the points meet
    assert muscle_lengths(model, state) == pytest.approx([0.0, np.hypot(0.55, 0.4330127 - 0.3)], abs=1e-7)
    # a subset of the muscles is judged by the whole model's size (m1 alone spans nothing here)
    with pytest.raises(DegeneratePathError):
        path_set(model, ["m1"]).evaluate(state.poses)
    assert path_set(model, ["m2"]).evaluate(state.poses).lengths[0] > 0.2


def test_the_tolerance_is_relative_to_the_model_size(tmp_path):
    """1e-6 × the span of the muscle paths: a 30 µm segment of a 3 mm model is a segment, a
    0.3 nm one is not; the neutral check (validate) uses the same tolerance."""
    from spinekit.core.paths import SEGMENT_RTOL, model_size, path_set
    from spinekit.core.posture import neutral_poses
    from spinekit.core.xmlio import load_model

    def tiny(gap_mm):
        text = (PENDULUM_MUSCLES.replace('length="m"', 'length="mm"')
                .replace('com="0 -0.5 0"', 'com="0 -1 0"')
                .replace('pos="0.25 -0.4330127018922193 0"', f'pos="{gap_mm} -1 0"')
                .replace('pos="-0.3 -0.3 0"', 'pos="-3 0 0"')
                .replace('pos="0 -0.5 0"', 'pos="0 -1 0"'))
        path = tmp_path / f"tiny{gap_mm}.xml"
        path.write_text(text)
        return load_model(str(path))

    ok = tiny(0.03)
    assert model_size(ok) == pytest.approx(np.hypot(3.03, 1.0) * 1e-3)
    assert path_set(ok).evaluate(neutral_poses(ok)).segment_lengths[0] == pytest.approx(3e-5)
    assert path_set(ok).tolerance == pytest.approx(SEGMENT_RTOL * model_size(ok))
    path = tmp_path / "tiny3e-07.xml"
    path.write_text((tmp_path / "tiny0.03.xml").read_text().replace('pos="0.03 -1 0"', 'pos="3e-07 -1 0"'))
    assert main(["validate", str(path)]) == 1  # 0.3 nm in a 3 mm model: M209 in the neutral posture


@pytest.mark.parametrize("model", ["thoracolumbar_ribcage.xml", "thoracolumbar_noribcage.xml"])
def test_shipped_models_keep_their_segments_in_shipped_postures(model):
    """The shipped models in shipped tasks stay far from the tolerance (their shortest segment
    over all shipped tasks is 0.15 mm, MFT_T11_T9_r in in_vivo/standing_extended; 0.72 µm)."""
    from spinekit.core.kinematics import solve_frame
    from spinekit.core.paths import path_set
    from spinekit.core.study import prepare_model
    from spinekit.core.task import load_task, variables
    from spinekit.core.xmlio import load_model

    base = load_model(os.path.join(ROOT, "models", "xml", model))
    for name in ["standing.xml", "flexion60.xml", "lift20_round_back.xml", "in_vivo/standing_axial_rotation.xml",
                 "in_vivo/lying_supine.xml", "in_vivo/standing_extended.xml"]:
        task = load_task(os.path.join(ROOT, "models", "tasks", name), base)
        mdl = prepare_model(base, task)
        ps = path_set(mdl)
        state = solve_frame(mdl, 0.0, variables(mdl, task, 0.0))
        shortest = ps.evaluate(state.poses).segment_lengths.min()
        assert shortest > 100 * ps.tolerance, (name, shortest, ps.tolerance)


# ----------------------------------------------------------------------------- 2: criterion weights


def _with_volumes(tmp_path, muscles: dict[str, str]) -> str:
    text = open(SMALL, encoding="utf-8").read()
    for name, volume in muscles.items():
        text = text.replace(f'<muscle name="{name}" ', f'<muscle name="{name}" volume="{volume}" ')
    path = tmp_path / "small_volumes.xml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("spec, expect", [
    ("quadratic:weight=volume", "criterion 'quadratic': weight=volume weights every muscle by its 'volume', "
                                "but no muscle of the model has one"),
    ("linear:weight=foo", "criterion 'linear': weight=foo names no per-muscle quantity of the model; "
                          "weight is one of none, strength, volume"),
])
def test_weight_without_model_data_is_an_error_on_the_option(spec, expect, tmp_path, capsys):
    """It used to fail in frame 0's recruitment, as ``<recruitment>:0: P703``."""
    rc = main(["run", SMALL, STANDING, "-o", str(tmp_path / "x"), "--criterion", spec, "-q"])
    lines = _lines(capsys.readouterr().err)
    assert rc == 1
    errors = [ln for ln in lines if ": T409: " not in ln]
    assert len(errors) == 1 and errors[0].startswith(f"--criterion:0: P703: {expect}"), lines


def test_weight_names_the_muscles_that_lack_the_data(tmp_path, capsys):
    path = _with_volumes(tmp_path, {"ES_l": "2e5", "MF_r": "1e5"})  # mm³
    assert main(["run", path, STANDING, "-o", str(tmp_path / "x"), "--criterion", "quadratic:weight=volume"]) == 1
    err = capsys.readouterr().err
    assert ("--criterion:0: P703: criterion 'quadratic': weight=volume weights every muscle by its 'volume', "
            "but 4 of the model's 6 muscles have none: 'ES_r', 'MF_l', 'RA_l', 'RA_r'; ") in err, err
    # every muscle with a volume: it runs
    full = _with_volumes(tmp_path, {m: "1e5" for m in ("ES_l", "ES_r", "MF_l", "MF_r", "RA_l", "RA_r")})
    assert main(["run", full, STANDING, "-o", str(tmp_path / "y"), "--criterion", "quadratic:weight=volume",
                 "-q"]) == 0


def test_weight_is_checked_before_any_frame_is_run(monkeypatch):
    from spinekit.core import registry
    from spinekit.core.study import run_study
    from spinekit.core.task import load_task
    from spinekit.core.xmlio import load_model

    model = load_model(SMALL)
    task = load_task(STANDING, model)
    solver = registry.solver("rigid")
    calls = []
    monkeypatch.setattr(type(solver), "solve_frame", lambda self, *a: calls.append(a))
    crit = registry.criterion("minmax:weight=volume", source="study.xml:7")
    assert crit.options_source == "study.xml:7"
    with pytest.raises(SpinekitError) as exc:
        run_study(model, task, criterion=crit, solver=solver)
    d = exc.value.diagnostics[0]
    assert (d.file, d.code) == ("study.xml:7", "P703") and "'ES_l', 'ES_r', 'MF_l' … and 3 more" in d.message
    assert calls == []
    with pytest.raises(SpinekitError) as exc:  # a spec string: the registry's default source
        run_study(model, task, criterion="polynomial:weight=volume", solver=solver)
    assert exc.value.diagnostics[0].file == "<plugins>" and calls == []


def test_check_weights_lists_a_few_and_counts_the_rest():
    from spinekit.core import registry

    crit = registry.criterion("quadratic:weight=volume", source="--criterion")
    names = [f"m{i}" for i in range(20)]
    vols = [1.0 if i % 5 == 0 else None for i in range(20)]
    with pytest.raises(SpinekitError) as exc:
        crit.check_weights(names, [100.0] * 20, {"volume": vols})
    msg = str(exc.value)
    assert msg.startswith("--criterion:0: P703: ") and "16 of the model's 20 muscles have none: " \
        "'m1', 'm2', 'm3', 'm4', 'm6' … and 11 more" in msg
    with pytest.raises(SpinekitError) as exc:  # not positive
        crit.check_weights(names[:3], [1.0] * 3, {"volume": [1.0, 0.0, float("nan")]})
    assert "2 of the model's 3 muscles have a 'volume' that is not: 'm1', 'm2'" in str(exc.value)
    strength = registry.criterion("linear:weight=strength", source="--criterion")
    with pytest.raises(SpinekitError) as exc:
        strength.check_weights(names[:2], [0.0, 5.0], {"volume": [None, None]})
    assert "'strength' that is not: 'm0'" in str(exc.value)
    registry.criterion("quadratic", source="--criterion").check_weights(names, [1.0] * 20, {"volume": vols})


def test_a_criterion_with_weights_of_its_own_is_not_checked_against_the_model():
    from spinekit.plugins.criteria.quadratic import QuadraticCriterion

    class Own(QuadraticCriterion):
        def muscle_weights(self, problem):
            return np.ones(problem.n)

    Own(weight="fibre_type").check_weights(["a"], [1.0], {"volume": [None]})


def test_the_late_check_stays_for_problems_built_by_hand():
    """A RecruitmentProblem without the data still fails in recruitment, and non-positive data
    names its muscles."""
    import scipy.sparse as sp

    from spinekit.core.recruitment import Recruiter, RecruitmentProblem

    C = sp.csc_matrix(np.array([[1.0, 1.0, 1.0]]))
    kw = dict(C_muscle=C, d=np.array([10.0]), strength=np.full(3, 100.0), equations=["e"],
              muscles=["a", "b", "c"], C_reaction=sp.csc_matrix((1, 0)), reactions=[])
    with pytest.raises(SpinekitError) as exc:
        Recruiter("quadratic:weight=volume").solve(RecruitmentProblem(**kw))
    assert str(exc.value).startswith("<recruitment>:0: P703: criterion 'quadratic': weight=volume needs "
                                     "per-muscle data 'volume'")
    with pytest.raises(SpinekitError) as exc:
        Recruiter("quadratic:weight=volume").solve(RecruitmentProblem(**kw, muscle_data={"volume": [1.0, -1.0, 1.0]}))
    assert "must be 3 finite positive numbers; not for 'b'" in str(exc.value)
    res = Recruiter("quadratic:weight=volume").solve(RecruitmentProblem(**kw, muscle_data={"volume": [1.0, 2.0, 1.0]}))
    assert res.forces.sum() == pytest.approx(10.0)


def test_weight_error_writes_nothing_to_the_output_folder(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["run", SMALL, STANDING, "-o", str(out), "--criterion", "quadratic:weight=volume", "-q"]) == 1
    assert not out.exists() and "--criterion:0: P703: criterion 'quadratic': weight=volume" in capsys.readouterr().err


def test_batch_checks_the_weight_against_each_model_before_running(tmp_path, capsys):
    out = tmp_path / "b"
    rc = main(["batch", SMALL, STANDING, "-o", str(out), "--solver", "rigid", "--quiet",
               "--grid", "criterion=polynomial|quadratic:weight=volume"])
    err = capsys.readouterr().err
    assert rc == 1 and not out.exists()
    assert "--grid:1: P703: model 'lumbar_small' (lumbar_small.xml): criterion 'quadratic': weight=volume" in err
