"""Outputs researchers publish: joint loads in disc frames, intradiscal pressure; the CSV/JSON
text and the atomic output folder they are written in (the rows of the tables and the manifest
are put together in `spinekit.core.study.run_files`).

Joint loads. The load a joint transmits is the generalized force τ (6,) on its six measures
(reactions of constrained measures and motors, FDK supplementary reactions, and the elastic
forces of bushings and torsional springs on the joint). Its physical wrench on the child body
is Jbᵀ τ (force; moment about the child body origin, world axes), by virtue of the measure
Jacobian Jb (virtual work). For an intervertebral joint (parent = inferior vertebra, child =
superior) that is the force and moment the inferior vertebra exerts on the superior one through
the disc. It is resolved at the disc centre (the child joint frame origin) in the **disc frame**:
the mid-plane orientation R_P·exp(½·log(R_Pᵀ R_C)) halfway between the parent and child joint
frames, whose y axis is the disc normal (superior). Compression is the force component along the
normal, positive when the discs are pressed together; shear_ap along x (anterior positive: the
superior vertebra pushed forward), shear_lat along z (right positive).

IDP = k · F_compression / A (Nachemson), k and A from the model's `<disc>` (MPa out).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass

import numpy as np

from spinekit.core.errors import Diagnostic, SpinekitError
from spinekit.core.model import Model
from spinekit.core.posture import Poses, frame_pose
from spinekit.core.spatial import exp_so3, log_so3, measures_and_jacobian, rot_zxy


@dataclass(frozen=True)
class JointLoad:
    """Load through one joint in its disc frame: force (N) and moment (N·m) of parent on child,
    at the child joint frame origin. Components: compression (along the disc normal, +pressing),
    shear_ap (+anterior), shear_lat (+right); moments about the disc frame axes: lateral bending
    (x), axial (y), flexion–extension (z, extension +)."""

    joint: str
    compression: float
    shear_ap: float
    shear_lat: float
    moment_lb: float
    moment_axial: float
    moment_fe: float
    idp_mpa: float | None = None


def disc_frame(model: Model, poses: Poses, joint: str) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,) m, rotation (3,3)) of the disc frame of ``joint`` in world axes."""
    j = model.joint_map[joint]
    _, RP = frame_pose(model, poses, j.parent, j.parent_frame)
    pC, RC = frame_pose(model, poses, j.child, j.child_frame)
    R = RP @ exp_so3(0.5 * log_so3(RP.T @ RC))
    return pC, R


def child_wrench(model: Model, poses: Poses, joint: str, tau) -> tuple[np.ndarray, np.ndarray]:
    """World force (3,) N on the child and moment (3,) N·m about the child joint frame origin
    for generalized measure forces ``tau`` (6,) of ``joint`` (tx..ry order; N, N·m)."""
    j = model.joint_map[joint]
    return frame_wrench(model, poses, j.parent, j.parent_frame, j.child, j.child_frame, tau)


def frame_wrench(model: Model, poses: Poses, parent: str, parent_frame: str, child: str, child_frame: str,
                 tau) -> tuple[np.ndarray, np.ndarray]:
    """`child_wrench` for a child frame measured relative to a parent frame like a six-dof
    joint (a joint's frames, or a bushing between frames)."""
    ra, Ra = poses.pose(parent)
    rb, Rb = poses.pose(child)
    fa, fb = model.frame(parent, parent_frame), model.frame(child, child_frame)
    _, _, Jb = measures_and_jacobian(ra, Ra, np.asarray(fa.origin), rot_zxy(fa.orientation),
                                     rb, Rb, np.asarray(fb.origin), rot_zxy(fb.orientation))
    w = Jb.T @ np.asarray(tau, dtype=float)
    F, M_origin = w[:3], w[3:]
    pC = rb + Rb @ np.asarray(fb.origin)
    M = M_origin - np.cross(pC - rb, F)
    return F, M


def disc_bushings(model: Model, joint: str) -> tuple:
    """Bushings between frames (no ``joint=``) that join the frames of ``joint``, either way
    round: the disc's elastic element written without ``joint=``, so part of the load it
    transmits. A bushing elsewhere between the two vertebrae (facets, ligaments) is not."""
    j = model.joint_map[joint]
    ends = {(j.parent, j.parent_frame, j.child, j.child_frame), (j.child, j.child_frame, j.parent, j.parent_frame)}
    return tuple(b for b in model.bushings if not b.joint and (b.parent, b.parent_frame, b.child, b.child_frame) in ends)


def bushing_wrench_on_child(model: Model, poses: Poses, joint: str, bushing, tau) -> tuple[np.ndarray, np.ndarray]:
    """World force (3,) N on ``joint``'s child and moment (3,) N·m about its child joint frame
    origin of a bushing of `disc_bushings` with generalized forces ``tau`` (6,)."""
    j = model.joint_map[joint]
    b = bushing
    F, M = frame_wrench(model, poses, b.parent, b.parent_frame, b.child, b.child_frame, tau)
    if b.child != j.child:  # written the other way round: the joint's child is the bushing's parent
        F, M = -F, -M
    at = frame_pose(model, poses, b.child, b.child_frame)[0]
    centre = frame_pose(model, poses, j.child, j.child_frame)[0]
    return F, M + np.cross(at - centre, F)


def joint_load(model: Model, poses: Poses, joint: str, tau, elastic=None) -> JointLoad:
    """`JointLoad` of ``joint`` from its generalized measure forces ``tau`` (6,) and, with the
    frame's `ElasticForces` ``elastic``, the `disc_bushings` between its two bodies."""
    F, M = child_wrench(model, poses, joint, tau)
    if elastic is not None:
        for b in disc_bushings(model, joint):
            Fb, Mb = bushing_wrench_on_child(model, poses, joint, b, elastic.force(b.name))
            F, M = F + Fb, M + Mb
    _, R = disc_frame(model, poses, joint)
    f, m = R.T @ F, R.T @ M
    idp = None
    disc = next((d for d in model.discs if d.joint == joint), None)
    if disc is not None:
        idp = float(idp_mpa(f[1], disc.area, disc.idp_factor))
    return JointLoad(joint, float(f[1]), float(f[0]), float(f[2]), float(m[0]), float(m[1]), float(m[2]), idp)


def idp_mpa(compression_n: float, area_m2: float, factor: float = 1.5) -> float:
    """Intradiscal pressure (MPa) = factor · compression (N) / area (m²) (Nachemson)."""
    return factor * compression_n / area_m2 / 1e6


# --------------------------------------------------------------------------- reading outputs

def output_error(path, message: str, line: int = 0) -> SpinekitError:
    """X011: an output file spinekit reads back (``plot``, `read_measures`) is not as it wrote it."""
    return SpinekitError(Diagnostic(os.fspath(path), line, "X011", f"{message} (not a file spinekit wrote, or "
                                                                   "edited since; run again to rewrite it)"))


def read_output_csv(path, columns: tuple[str, ...] = (), integers: tuple[str, ...] = (),
                    numbers: tuple[str, ...] = ()) -> list[dict]:
    """The rows of an output CSV spinekit wrote; X011 when it lacks one of ``columns``, a row has
    more or fewer cells than the header, a cell of ``integers`` is not an integer or one of
    ``numbers`` is neither empty nor a finite number (X001 when it cannot be read)."""
    from spinekit.core.xmlio import InputFileError, read_input_bytes

    try:  # spinekit's own output: no input-file size limit (a long motion's muscles.csv is large)
        text = read_input_bytes(path, limit=None).decode("utf-8")
    except InputFileError as exc:
        raise SpinekitError(exc.diagnostic(path)) from None
    except UnicodeDecodeError:
        raise output_error(path, "not UTF-8 text") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        missing = [c for c in columns if c not in (reader.fieldnames or [])]
        if missing:
            raise output_error(path, f"lacks the column(s) {', '.join(missing)}")
        rows = list(reader)
    except csv.Error as exc:
        raise output_error(path, f"does not read as CSV: {exc}", reader.line_num + 1) from None
    width = len(reader.fieldnames or ())
    for k, r in enumerate(rows, start=2):
        if None in r or None in r.values():  # DictReader's marks of a long and of a short row
            cells = sum(v is not None for c, v in r.items() if c is not None) + len(r.get(None) or ())
            raise output_error(path, f"a row of {cells} cells under a header of {width} columns", k)
        for c in integers:
            try:
                int(r[c])
            except (TypeError, ValueError):
                raise output_error(path, f"{c} = {r[c]!r} is not an integer", k) from None
        for c in numbers:
            if r[c] != "" and not _finite(r[c]):
                raise output_error(path, f"{c} = {r[c]!r} is not a finite number", k)
    return rows


def _finite(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def read_measures(folder) -> list[tuple[float, dict[str, np.ndarray]]]:
    """A run's joint measures back from ``FOLDER/measures.csv``: per frame, (time s, joint name →
    six values in MEASURES order, m and rad; measures the file does not list are 0, as a
    constrained measure is). For `URDFPlan.configuration` (the run's postures in a URDF)."""
    from spinekit.core.model import MEASURES

    path = os.path.join(os.fspath(folder), "measures.csv")
    rows = read_output_csv(path, ("frame", "time", "joint", "measure", "value_si"), integers=("frame",))
    frames: dict[int, tuple[float, dict]] = {}
    for k, r in enumerate(rows, start=2):
        try:
            t, v, m = float(r["time"]), float(r["value_si"]), MEASURES.index(r["measure"])
        except ValueError:
            raise output_error(path, f"row {r!r} is not a time, a measure name and a value", k) from None
        _, joints = frames.setdefault(int(r["frame"]), (t, {}))
        joints.setdefault(r["joint"], np.zeros(6))[m] = v
    return [frames[i] for i in sorted(frames)]


# --------------------------------------------------------------------------- writing

def csv_text(header: list[str], rows: list[list]) -> str:
    """CSV text of ``header`` and ``rows``; floats to 9 significant digits (units are in the
    column names, e.g. ``force_n``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_fmt(x) for x in r])
    return buf.getvalue()


def _fmt(x):
    if isinstance(x, float):
        return f"{x + 0.0:.9g}"  # + 0.0: no "-0" in the files
    return x


def json_text(obj) -> str:
    """``obj`` as the project writes JSON files: indented, keys sorted, numpy values as numbers,
    NaN and infinities as null (strict JSON)."""
    return json.dumps(_strict(obj), indent=2, sort_keys=True, default=_json_default, allow_nan=False) + "\n"


def _strict(o):
    if isinstance(o, dict):
        return {k: _strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_strict(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, (np.bool_, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return _strict(o.tolist())
    return o


#: what a folder spinekit may replace holds: a run's manifest.json or a comparison's
#: summary.json, otherwise only files of these kinds and the per-task ``runs`` folder
OUTPUT_MARKS = ("manifest.json", "summary.json")
#: the tables every finished run folder holds beside its manifest (`study.run_files`)
RUN_TABLES = ("joint_loads.csv", "muscles.csv", "joint_forces.csv", "measures.csv")
#: the plots of a run folder (`spinekit.plot.plot_outputs`), and the formats they are written in
PLOT_STEMS = ("loads_along_spine", "muscle_activity", "idp_over_time")
PLOT_SUFFIXES = (".png", ".svg", ".pdf")
_OUTPUT_SUFFIXES = (".csv", ".json", *PLOT_SUFFIXES)  # tables, manifests, plots
#: the traceback of a crash, which the CLI writes into an output folder holding no earlier run
CRASH_LOG = "spinekit-crash.log"


def spinekit_json(path: str, name: str) -> bool:
    """Whether ``path`` is a JSON file spinekit wrote as ``name``: a run's manifest.json (its
    ``versions`` name spinekit) or a study's summary.json (solver and criterion, and the model
    or models)."""
    try:
        with open(path, encoding="utf-8") as fh:
            obj = json.load(fh)
    except (OSError, ValueError, RecursionError):  # (nested beyond the recursion limit)
        return False
    if not isinstance(obj, dict):
        return False
    if name == "manifest.json":
        return isinstance(obj.get("versions"), dict) and "spinekit" in obj["versions"]
    return {"solver", "criterion"} <= set(obj) and ("model" in obj or "models" in obj)


def _foreign_entries(path: str, top: bool = True) -> list[str]:
    """What in the folder ``path`` spinekit did not write: entries other than its output files
    (.csv, .json, .png, the crash log) and, at the top, a ``runs`` folder of run folders, each
    with its own manifest."""
    foreign = []
    for e in sorted(os.listdir(path)):
        full = os.path.join(path, e)
        if os.path.islink(full):
            foreign.append(e)
        elif top and e == "runs" and os.path.isdir(full):
            for r in sorted(os.listdir(full)):
                run = os.path.join(full, r)
                if os.path.islink(run) or not os.path.isdir(run) or \
                        not spinekit_json(os.path.join(run, "manifest.json"), "manifest.json"):
                    foreign.append(f"runs/{r}")
                else:
                    foreign += [f"runs/{r}/{x}" for x in _foreign_entries(run, top=False)]
        elif not ((e.endswith(_OUTPUT_SUFFIXES) and os.path.isfile(full)) or e == CRASH_LOG):
            foreign.append(e)
    return foreign


def run_folder_strangers(path: str) -> list[str]:
    """What in the run folder ``path`` is not named as a file spinekit writes there (its tables,
    manifest.json, the crash log, its plots in png/svg/pdf): a user's file, a subfolder, a link.
    A batch replaces its own run folders, so only these names count as its own there."""
    own = {*RUN_TABLES, "manifest.json", CRASH_LOG, *(s + x for s in PLOT_STEMS for x in PLOT_SUFFIXES)}
    return [e for e in sorted(os.listdir(path))
            if e not in own or os.path.islink(os.path.join(path, e)) or not os.path.isfile(os.path.join(path, e))]


def _check_replaceable(given: str, path: str, owned: bool = False) -> None:
    """X009 unless ``path`` is new, an empty folder or a folder spinekit wrote (a run, a
    comparison, a validation: its manifest.json or summary.json read as spinekit's, nothing else
    in it but output files): an output never replaces a user's files or folders. ``owned``: the
    caller owns the folder's name (a batch's run folder), so a folder of the files spinekit
    writes there (`run_folder_strangers`) is replaced also when its manifest is missing or does
    not read."""
    def refuse(why: str):
        raise SpinekitError(Diagnostic(given, 0, "X009", f"cannot write the output folder: {why}"))

    if not os.path.lexists(path):
        return
    if not os.path.isdir(path) or os.path.islink(path):
        refuse("it exists and is not a folder; give a new folder path")
    cwd = os.path.abspath(os.getcwd())
    if cwd == path or cwd.startswith(path.rstrip(os.sep) + os.sep):
        refuse("it is the current folder or contains it; give a new folder path")
    if not os.access(path, os.W_OK):
        refuse("it is read-only; give another folder, or make it writable")
    try:
        entries = os.listdir(path)
        if not entries:
            return
        foreign = run_folder_strangers(path) if owned else _foreign_entries(path)
    except OSError as exc:
        refuse(exc.strerror or str(exc))
    if owned and foreign:
        listed = ", ".join(foreign[:4]) + (f" and {len(foreign) - 4} more" if len(foreign) > 4 else "")
        refuse(f"the run folder holds {listed}, which spinekit did not write; move it out of the folder")
    marked = any(m in entries and spinekit_json(os.path.join(path, m), m) for m in OUTPUT_MARKS)
    if foreign or not (marked or owned or entries == [CRASH_LOG]):
        listed = ", ".join(foreign[:4]) + (f" and {len(foreign) - 4} more" if len(foreign) > 4 else "")
        refuse("it is a folder spinekit did not write" + (f" (it holds {listed})" if foreign else
               " (no manifest.json or summary.json that spinekit wrote)") + "; give a new or empty folder, "
               "or remove it first")


class OutputFolder:
    """Writes a run's files into a temporary sibling folder and renames it into place on
    `commit()`, so a failed or killed run never leaves a half-written output folder.
    An existing ``path`` is replaced only if spinekit wrote it (X009 otherwise, raised here).
    ``owned``: see `_check_replaceable`. Use as a context manager: an exception discards the
    temporary folder."""

    def __init__(self, path: str, force: bool = True, *, owned: bool = False):
        self.path = os.path.abspath(os.fspath(path))
        parent = os.path.dirname(self.path)
        _check_replaceable(os.fspath(path), self.path, owned)
        try:
            os.makedirs(parent, exist_ok=True)
            self.tmp = tempfile.mkdtemp(prefix=".tmp-" + os.path.basename(self.path) + "-", dir=parent)
        except OSError as exc:
            raise SpinekitError(Diagnostic(os.fspath(path), 0, "X009", "cannot write the output folder: "
                                           f"{exc.strerror or exc}")) from None
        share(self.tmp, 0o777)  # mkdtemp makes it private; the result is not
        self.force = force

    def write(self, name: str, text: str) -> str:
        p = os.path.join(self.tmp, name)
        try:
            with open(p, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
        except OSError as exc:  # named as the file it was to become: the temporary folder goes
            raise OSError(exc.errno, exc.strerror, os.path.join(self.path, name)) from exc
        return p

    def write_json(self, name: str, obj) -> str:
        return self.write(name, json_text(obj))

    def file(self, name: str) -> str:
        """Path inside the temporary folder (for writers such as matplotlib)."""
        return os.path.join(self.tmp, name)

    def commit(self) -> str:
        """Move the temporary folder into place (replacing an old one only with ``force``;
        FileExistsError otherwise) and return the final path."""
        if os.path.exists(self.path):
            if not self.force:
                shutil.rmtree(self.tmp, ignore_errors=True)
                raise FileExistsError(self.path)
            old = self.path + ".old-" + os.path.basename(self.tmp)
            os.replace(self.path, old)
            os.replace(self.tmp, self.path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.tmp, self.path)
        return self.path

    def discard(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.discard()
        return False


_UMASK: list[int] = []


def share(path: str, mode: int) -> None:
    """chmod ``path`` to ``mode`` (0o777 folders, 0o666 files) less the process umask, keeping
    the owner's read and write; a file system that refuses chmod is left as it is."""
    if not _UMASK:  # read once: os.umask can only be read by setting it
        m = os.umask(0o022)
        os.umask(m)
        _UMASK.append(m)
    try:
        os.chmod(path, (mode & ~_UMASK[0]) | (0o700 if mode & 0o100 else 0o600))
    except OSError:
        pass


def empty_folder_path() -> SpinekitError:
    """X009 for an empty output folder path (``-o ""``; ``abspath("")`` is the current folder)."""
    return SpinekitError(Diagnostic("-o", 0, "X009", "cannot write the output folder: the path is empty; "
                                    "give a folder path"))


def check_output(path: str, *, owned: bool = False) -> None:
    """Raise SpinekitError X009 now if ``path`` (an output folder) cannot be written, so that a
    study does not run for nothing (``owned``: see `OutputFolder`). Parent folders made for the
    check are removed again."""
    if not os.fspath(path).strip():
        raise empty_folder_path()
    made = []  # missing ancestors, deepest first: OutputFolder makes them
    parent = os.path.dirname(os.path.abspath(os.fspath(path)))
    while parent and not os.path.lexists(parent) and parent != os.path.dirname(parent):
        made.append(parent)
        parent = os.path.dirname(parent)
    try:
        OutputFolder(path, owned=owned).discard()
    finally:
        for d in made:
            try:
                os.rmdir(d)
            except OSError:
                break


def _json_default(o):
    return str(o)  # what `_strict` leaves (paths, other objects)
