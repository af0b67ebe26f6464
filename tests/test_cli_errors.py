"""Every command answers bad input with exit 1 and `FILE:LINE: CODE: message` lines (or one line
for a non-file failure), never a traceback, and leaves no output behind (issue 10)."""

import os
import re

import pytest

from spinekit.cli.main import main

ROOT = os.path.dirname(os.path.dirname(__file__))
BAD = os.path.join(ROOT, "tests", "bad_inputs")
SMALL = os.path.join(ROOT, "models", "xml", "examples", "lumbar_small.xml")
TASK = os.path.join(ROOT, "models", "tasks", "standing.xml")
LINE = re.compile(r"^.+:\d+: [A-Z]\d{3}: .+$")


def _check(capsys, rc, code):
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "Traceback" not in err and "U901" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and all(LINE.match(ln) for ln in lines), err
    assert any(f": {code}: " in ln for ln in lines), err


@pytest.mark.parametrize("argv", [
    ["info", "{bad}"],
    ["graph", "{bad}"],
    ["run", "{bad}", TASK, "-o", "{out}", "--solver", "rigid"],
    ["batch", "{bad}", TASK, "-o", "{out}", "--solver", "rigid", "--quiet", "--executor", "local:workers=1"],
    ["to-urdf", "{bad}", "-o", "{out}/m.urdf"],
    ["to-osim", "{bad}", "-o", "{out}/m.osim"],
], ids=lambda a: a[0])
def test_model_commands_report_model_errors(argv, tmp_path, capsys):
    out = tmp_path / "out"
    args = [a.format(bad=os.path.join(BAD, "negative_mass.xml"), out=out) for a in argv]
    _check(capsys, main(args), "M205")
    assert not out.exists() or not [p for p in out.rglob("*") if p.suffix in (".urdf", ".osim", ".csv")]


@pytest.mark.parametrize("argv,code", [
    (["run", SMALL, os.path.join(BAD, "task_negative_load.xml"), "-o", "{out}", "--solver", "rigid"], "T401"),
    (["from-urdf", os.path.join(BAD, "wrong_root.xml"), "-o", "{out}/m.xml"], "E804"),
    (["import-osim", os.path.join(BAD, "wrong_root.xml"), "-o", "{out}/m.xml"], "X006"),
    (["run", SMALL, TASK, "-o", "{out}", "--solver", "nonexistent"], "P701"),
    (["run", SMALL, TASK, "-o", "{out}", "--criterion", "polynomial:p=abc"], "P703"),
    (["batch", SMALL, TASK, "-o", "{out}", "--grid", "flexon=0:10:5", "--quiet"], "Y402"),
    (["validate", os.path.join(BAD, "entity_bomb.xml")], "X005"),
], ids=lambda a: a[0] if isinstance(a, list) else a)
def test_other_inputs(argv, code, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    args = [a.format(out=out) for a in argv]
    _check(capsys, main(args), code)
    assert not (out / "m.xml").exists()


def test_internal_errors_are_one_line_and_logged(tmp_path, capsys, monkeypatch):
    """An unexpected exception prints one line asking for a report; the traceback goes to a log
    file in the output folder."""
    import spinekit.core.study as study

    def boom(*a, **k):
        raise ZeroDivisionError("simulated bug")

    monkeypatch.setattr(study, "run_study", boom)
    out = tmp_path / "o"
    out.mkdir()
    rc = main(["run", SMALL, TASK, "-o", str(out), "--solver", "rigid"])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and "U901" in err and "Traceback" not in err
    log = out / "spinekit-crash.log"
    assert log.exists() and "ZeroDivisionError" in log.read_text()
    monkeypatch.undo()  # the folder holding only the crash log takes the run that follows
    assert main(["run", SMALL, TASK, "-o", str(out), "--solver", "rigid", "-q"]) == 0
    assert (out / "manifest.json").exists() and not log.exists()


def test_validate_checks_tasks_against_the_models_given_with_them(tmp_path, capsys):
    task = tmp_path / "t.xml"
    task.write_text('<task name="t">\n<posture flexion="0"/>\n<support bodies="spleen"/>\n'
                    '<hand-load mass="5" x="0.3" y="0.3"/>\n</task>\n')
    pendulum = os.path.join(ROOT, "models", "xml", "examples", "pendulum.xml")
    assert main(["validate", str(task)]) == 0  # alone, the task file is fine
    capsys.readouterr()
    assert main(["validate", pendulum, str(task)]) == 1
    err = capsys.readouterr().err
    assert f"{task}:3: T406: support names 'spleen'" in err and f"{task}:4: T407:" in err


def test_a_crash_leaves_an_earlier_run_in_the_output_folder_untouched(tmp_path, monkeypatch, capsys):
    import spinekit.core.study as study

    out = tmp_path / "o"
    assert main(["run", SMALL, TASK, "-o", str(out), "--solver", "rigid", "-q"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise ZeroDivisionError("simulated bug")

    monkeypatch.setattr(study, "run_study", boom)
    assert main(["run", SMALL, TASK, "-o", str(out), "--solver", "rigid"]) == 1
    err = capsys.readouterr().err
    log = err.rsplit("log ", 1)[1].strip()
    assert not log.startswith(str(out)) and "ZeroDivisionError" in open(log).read()
    os.remove(log)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _codes(err):
    return [re.search(r":\d+: ([A-Z]\d{3}): ", ln).group(1) for ln in err.splitlines() if ln.strip()]


def test_run_reports_model_task_options_and_output_together(tmp_path, capsys):
    """A bad model, a bad task, unknown plugins, a bad stiffness scale and an output that is a
    file: one pass, every problem, nothing run or written."""
    blocker = tmp_path / "notes.txt"
    blocker.write_text("mine")
    task = os.path.join(BAD, "task_negative_load.xml")
    rc = main(["run", os.path.join(BAD, "negative_mass.xml"), task, "-o", str(blocker),
               "--criterion", "minmx", "--solver", "fdkk", "--stiffness-scale", "-1"])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert _codes(err) == ["M205", "T401", "F603", "P701", "P701", "X009"], err
    assert "--stiffness-scale:0: F603: stiffness scale: expected a number in (0, 1000], got -1" in err
    assert blocker.read_text() == "mine"
    # the task is also checked against the model when the model loads; files given in the
    # wrong order are both named
    rc = main(["run", TASK, SMALL, "-o", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1 and _codes(err) == ["X006", "X006"], err


@pytest.mark.parametrize("scale", ["0", "nan", "inf", "1001"])
def test_stiffness_scale_out_of_range_is_f603(scale, tmp_path, capsys):
    rc = main(["run", SMALL, TASK, "-o", str(tmp_path / "o"), "--solver", "rigid", "--stiffness-scale", scale])
    _check(capsys, rc, "F603")
    assert not (tmp_path / "o").exists()


def test_graph_to_a_folder_or_a_missing_folder_is_x012(tmp_path, capsys):
    fourbar = os.path.join(ROOT, "models", "xml", "examples", "fourbar.xml")
    for out in (tmp_path, tmp_path / "nope" / "g.dot"):
        _check(capsys, main(["graph", fourbar, "-o", str(out)]), "X012")
    assert os.listdir(tmp_path) == []


def test_compare_ribcage_frame_outside_the_task_is_t401(tmp_path, capsys):
    motion = os.path.join(ROOT, "models", "tasks", "flexion_extension_dynamic.xml")
    rc = main(["compare-ribcage", motion, "--frame", "99", "--solver", "fdkk", "-o", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1 and _codes(err) == ["T401", "P701"], err
    assert "--frame:0: T401: frame 99 is outside task 'flexion_extension_dynamic', which has 31 frame(s)" in err


def test_validate_reports_a_broken_tasks_model_problems_too(tmp_path, capsys):
    task = tmp_path / "t.xml"
    task.write_text('<task name="t">\n<posture flexion="0"/>\n<support bodies="spleen" fraction="1.5"/>\n'
                    '<load name="x" body="T13" force="0 -1 0"/>\n</task>\n')
    assert main(["validate", SMALL, str(task)]) == 1
    err = capsys.readouterr().err
    assert _codes(err) == ["T401", "T406", "T406"], err
    assert err.count("(with model") == 2


def test_batch_checks_plugin_specs_even_when_a_file_is_bad(tmp_path, capsys):
    rc = main(["batch", SMALL, os.path.join(BAD, "task_negative_load.xml"), "-o", str(tmp_path / "b"),
               "--criterion", "minmx", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and "T401" in _codes(err) and "--criterion:0: P701: unknown criterion 'minmx'" in err


@pytest.mark.skipif(not hasattr(os, "mkfifo") or not os.path.exists("/dev/zero"), reason="POSIX devices")
def test_devices_and_pipes_are_not_read(tmp_path, capsys):
    """X001 for a device or a pipe, before reading: /dev/zero has no end (it used to fill the
    memory) and a pipe without writer never closes (it used to hang)."""
    fifo = tmp_path / "model.xml"
    os.mkfifo(fifo)
    assert main(["validate", "/dev/zero", str(fifo)]) == 1
    err = capsys.readouterr().err
    assert "/dev/zero:0: X001: is not a regular file (a device, pipe or socket)" in err
    assert f"{fifo}:0: X001: is not a regular file" in err


def test_a_binary_idp_csv_is_x003(tmp_path, capsys):
    data = tmp_path / "d.csv"
    data.write_bytes(b"task_id,level\n\x89PNG\xff\xfe\n")
    assert main(["validate-idp", "--data", str(data), "-o", str(tmp_path / "o"), "--solver", "rigid"]) == 1
    err = capsys.readouterr().err
    assert f"{data}:0: X003: not UTF-8 text" in err and "Traceback" not in err and "U901" not in err
    assert not (tmp_path / "o").exists()


def test_numbers_of_no_physical_size_are_refused_before_a_run(tmp_path, capsys):
    """A body of 1e308 kg overflowed the frame's equations (U901), a duration of 1e-300 s made
    NaN rates (T404 'nan deg'), an FDK tolerance of 1e-300 made the SVD fail (U901): each is now
    refused with its code, at its line or option, all at once."""
    src = os.path.join(ROOT, "models", "xml", "examples", "lumbar_small.xml")
    text = open(src, encoding="utf-8").read()
    head, rest = text.split('mass="', 1)
    model = tmp_path / "m.xml"
    model.write_text(head + 'mass="1e308' + rest[rest.index('"'):], encoding="utf-8")
    task = tmp_path / "t.xml"
    task.write_text('<?xml version="1.0"?>\n<task name="d" frames="3" duration="1e-300">\n'
                    '  <posture time="0" flexion="0"/>\n</task>\n', encoding="utf-8")
    assert main(["run", str(model), str(task), "--solver", "fdk:tolerance=1e-300", "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    line = (head.count("\n") + 1)
    assert f"{model}:{line}: M208: " in err and "1e308 is beyond ±1e12" in err
    assert f"{task}:2: T401: duration 1e-300 s is shorter than 0.001 s" in err
    assert "--solver:0: P703: solver 'fdk': tolerance must be a number ≥ 0.0001" in err
    assert "U901" not in err and not (tmp_path / "o").exists()


def test_postures_beyond_the_joint_limits_are_refused_before_a_run_and_by_validate_study(tmp_path, capsys):
    """T404 is an input problem: `run` says it before the first frame and writes nothing (it left
    a manifest), and `validate STUDY` checks each planned run (a grid value beyond the limits
    passed validation and failed every run of the batch)."""
    model = os.path.join(ROOT, "models", "xml", "examples", "lumbar_small.xml")
    task = tmp_path / "t.xml"
    task.write_text('<task name="f" frames="1"><posture flexion="60"/></task>')
    out = tmp_path / "o"
    assert main(["run", model, str(task), "-o", str(out), "--solver", "rigid"]) == 1
    err = capsys.readouterr().err
    assert f"{task}:1: T404: frame 0 (t = 0 s): L5S1.rz = -30 deg is outside the model's limits" in err
    assert not out.exists()
    ok_task = tmp_path / "ok.xml"
    ok_task.write_text('<task name="g" frames="1"><posture flexion="10"/></task>')
    study = tmp_path / "s.xml"
    study.write_text(f'<study name="s" schema-version="1"><model file="{model}"/><task file="{ok_task}"/>'
                     '<grid><parameter name="flexion" values="10|60"/></grid></study>')
    assert main(["validate", str(study)]) == 1
    cap = capsys.readouterr()
    assert "T404: frame 0 (t = 0 s): L5S1.rz = -30 deg" in cap.err and "(run lumbar_small__g__flexion=60__" in cap.err
    assert "flexion=10" not in cap.err and ": ok (" not in cap.out


def test_exporters_say_the_model_the_options_and_the_output_file_together(tmp_path, capsys):
    """to-urdf, to-osim and export check the output path before exporting, with the model's and
    the options' problems (the -o and --frame-mass problems came only once the model was fixed;
    --frame-mass was located at the model file)."""
    bad = tmp_path / "m.xml"
    bad.write_text("<model name='m'>", encoding="utf-8")
    out = str(tmp_path / "none" / "x.urdf")
    assert main(["to-urdf", str(bad), "-o", out, "--frame-mass", "-1"]) == 1
    codes = [(ln.split(":")[0], ln.split(": ")[1]) for ln in capsys.readouterr().err.splitlines()]
    assert codes == [(str(bad), "X004"), ("--frame-mass", "P703"), (out, "X012")], codes
    for cmd, path in (("to-osim", str(tmp_path / "none" / "x.osim")), ("export", out)):
        assert main([cmd, str(bad), "-o", path]) == 1
        err = capsys.readouterr().err
        assert f"{bad}:1: X004: " in err and f"{path}:0: X012: " in err, err
    assert main(["to-osim", os.path.join(ROOT, "models", "xml", "examples", "fourbar.xml"), "-o", str(tmp_path)]) == 1
    assert f"{tmp_path}:0: X012: cannot write the output file: it is a folder" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["nan", "inf", "-infinity"])  # xs:double knows NaN and INF only
def test_a_non_finite_number_the_schema_does_not_know_is_m208_alone(tmp_path, capsys, text):
    """Lower-case nan and inf were S104 'is not a number' (the schema) and M208 'is not a
    finite number' (the reader) on the same attribute: now the M208 only."""
    model = tmp_path / "m.xml"
    model.write_text(f'<model name="m">\n<body name="a" mass="{text}" com="0 0 0" inertia="1 1 1 0 0 0"/>\n'
                     '<joint name="j" type="weld" parent="ground" child="a"/>\n</model>\n', encoding="utf-8")
    assert main(["validate", str(model)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err == [f"{model}:2: M208: <body> attribute 'mass': {text} is not a finite number"], err


def test_small_input_problems_are_located_and_said_once(tmp_path, capsys):
    """The reference subject's problem at its line (was line 0); a NaN inertia is M208 only (a
    spurious M206 'principal moments 0, 0, 0' followed); two task loads of one name are T401; a
    solver's stiffness_scale beyond --stiffness-scale's range is P703 (1e9 was accepted)."""
    model = tmp_path / "m.xml"
    model.write_text('<model name="m">\n<reference-subject mass="-70" height="1.7"/>\n'
                     '<body name="a" mass="1" com="0 0 0" inertia="NaN 1 1 0 0 0"/>\n'
                     '<joint name="j" type="weld" parent="ground" child="a"/>\n</model>\n', encoding="utf-8")
    task = tmp_path / "t.xml"
    task.write_text('<task name="d" frames="1">\n<posture flexion="0"/>\n<load name="p" body="a" force="1 0 0"/>\n'
                    '<load name="p" body="a" force="0 1 0"/>\n</task>\n', encoding="utf-8")
    assert main(["run", str(model), str(task), "-o", str(tmp_path / "o"), "--solver", "rigid:stiffness_scale=1e9"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert f"{model}:2: M215: reference-subject mass and height must be positive" in err
    assert f"{model}:3: M208: <body> attribute 'inertia': NaN is not a finite number" in err
    assert not [ln for ln in err if "M206" in ln]
    assert f"{task}:4: T401: two loads are named 'p' (the first at line 3); give each its own name" in err
    assert any(ln.startswith("--solver:0: P703: solver 'rigid': stiffness_scale must be a number in (0, 1000]")
               for ln in err), err


def test_a_full_disk_or_read_only_folder_is_x009_not_a_bug(tmp_path, monkeypatch, capsys):
    """A write the machine refuses (disk full, read-only, over quota) is X009 naming the file,
    in `run`, in `batch` (the batch's own files) and in one run of a batch (its summary row);
    it was U901, an internal error, and a crash log that could not be written either crashed
    again with a traceback."""
    import errno

    import spinekit.core.batch as batch
    import spinekit.core.results as results

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(results, "open", lambda path, *a, **k: full(path), raising=False)
    assert main(["run", SMALL, TASK, "-o", str(tmp_path / "o"), "--solver", "rigid", "-q"]) == 1
    err = capsys.readouterr().err
    assert err.endswith(": X009: cannot write: No space left on device\n") and err.count("\n") == 1, err
    # named as the file it was to be, not the temporary folder's (gone by then)
    assert "U901" not in err and f"{tmp_path / 'o' / 'joint_loads.csv'}:0: X009" in err, err
    out = tmp_path / "b"
    assert main(["batch", SMALL, TASK, "-o", str(out), "--solver", "rigid", "-q"]) == 1  # its runs fail
    (row,) = _summary_rows(out / "summary.csv")
    assert row["status"] == "failed" and ": X009: cannot write: No space left on device" in row["error"], row
    assert not list(out.glob("*/spinekit-crash.log"))  # not a bug: no crash log for it
    monkeypatch.setattr(batch, "atomic_write", full)  # now the batch's own summary cannot be written
    assert main(["batch", SMALL, TASK, "-o", str(tmp_path / "b2"), "--solver", "rigid", "-q"]) == 1
    err = capsys.readouterr().err
    assert err.strip().endswith("X009: cannot write: No space left on device") and "Traceback" not in err, err


def test_a_crash_log_that_cannot_be_written_in_the_folder_goes_to_a_temporary_file(tmp_path, monkeypatch, capsys):
    import builtins

    import spinekit.cli.main as cli_main
    import spinekit.core.study as study

    def boom(*a, **k):
        raise ZeroDivisionError("simulated bug")

    def refuse(path, *a, **k):
        if str(path).endswith("spinekit-crash.log"):
            raise PermissionError(13, "Permission denied", str(path))
        return builtins.open(path, *a, **k)

    monkeypatch.setattr(study, "run_study", boom)
    monkeypatch.setattr(cli_main, "open", refuse, raising=False)
    out = tmp_path / "o"
    out.mkdir()
    assert main(["run", SMALL, TASK, "-o", str(out), "--solver", "rigid"]) == 1
    err = capsys.readouterr().err
    log = err.rsplit("log ", 1)[1].strip()
    assert "U901" in err and "Traceback" not in err and not log.startswith(str(out))
    assert "ZeroDivisionError" in builtins.open(log).read()
    os.remove(log)


def _summary_rows(path):
    import csv

    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("argv, code", [
    (["run", SMALL, TASK, "--solver", "rigid"], "X009"),
    (["batch", SMALL, TASK, "--solver", "rigid"], "X009"),
    (["to-urdf", SMALL], "X012"),
    (["to-osim", SMALL], "X012"),
    (["graph", SMALL], "X012"),
])
def test_an_empty_output_path_is_said_so(argv, code, tmp_path, capsys, monkeypatch):
    """-o "": run said 'it is the current folder' with an empty FILE, to-urdf 'No such file',
    graph printed to stdout and exited 0."""
    monkeypatch.chdir(tmp_path)
    assert main(argv + ["-o", ""]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"-o:0: {code}: cannot write the output ") and "the path is empty" in err
    assert not os.listdir(tmp_path)
