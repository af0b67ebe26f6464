"""Headless plots of study results, PNG by default, SVG or PDF on request (matplotlib's Agg canvas; no display, no pyplot state).

`plot_outputs(folder)` reads a run folder written by `spinekit run` (``joint_loads.csv``,
``muscles.csv``, ``manifest.json``) and writes, into the same folder:

- ``loads_along_spine.png``: disc compression and AP shear per level (T1T2 at the top … L5S1 at
  the bottom) for the first frame, the frame of peak L4L5 compression and the last frame;
- ``muscle_activity.png``: heat map of muscle activity (f/N) by muscle group (rows) over the
  frames (columns, labelled with the task time in s as the IDP plot's axis) — the largest
  activity in the group, and the force-weighted mean Σ(f·a)/Σf as a second panel; groups come
  from muscles.csv's ``group`` column (older folders: the model named in the manifest when it
  can be read), else from the muscle-name prefix;
- ``idp_over_time.png`` (only for motions, more than one frame): IDP of every level with a
  ``<disc>`` against time, lumbar levels highlighted.

`plot_idp_scatter` and `plot_ribcage_comparison` draw the figures of the validation studies.
"""

from __future__ import annotations

import json
import os
import re
from collections import OrderedDict, defaultdict
from collections.abc import Sequence

import numpy as np

from spinekit.core.results import PLOT_STEMS, PLOT_SUFFIXES, output_error, read_output_csv

ORDER = ("T1T2", "T2T3", "T3T4", "T4T5", "T5T6", "T6T7", "T7T8", "T8T9", "T9T10", "T10T11", "T11T12",
         "T12L1", "L1L2", "L2L3", "L3L4", "L4L5", "L5S1")


#: the formats the plots are written in (``--format``), and the default resolution (``--dpi``)
FORMATS = tuple(x.lstrip(".") for x in PLOT_SUFFIXES)
DPI = 110


def _figure(w=6.4, h=4.8):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, dpi: float | None = None) -> str:
    """Write ``fig`` to ``path`` in the format its extension names (png, svg, pdf; png for any
    other), at ``dpi`` (default `DPI`; the raster resolution of a png)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    fig.tight_layout()
    fig.savefig(path, format=ext if ext in FORMATS else "png", dpi=dpi or DPI)
    return path


def _title(fig, text: str, size: float = 10, width: int = 95) -> None:
    """A figure title wrapped to ``width`` characters a line (a long solver spec ran off the edges)."""
    import textwrap

    if text:
        fig.suptitle("\n".join(textwrap.fill(line, width) for line in text.split("\n")), fontsize=size)


def _level_colours(joints):
    """One colour per joint of ``joints`` (in level order: `_level_key`) from a sequential map
    spread over the joints drawn (the top one light … the bottom one dark), so neighbouring
    levels have neighbouring colours (a cycle of 10 repeated itself over 17)."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    rank = {j: i for i, j in enumerate(sorted(joints, key=_level_key))}
    hi = max(len(joints) - 1, 1)
    return [cmap(0.9 * (1 - rank[j] / hi)) for j in joints]


def _read_json(path) -> dict:
    """An output JSON object spinekit wrote (X011 when it is not one)."""
    try:
        with open(path, encoding="utf-8") as fh:
            obj = json.load(fh)
    except (OSError, ValueError, RecursionError):  # (nested beyond the recursion limit)
        raise output_error(path, "is not a JSON object") from None
    if not isinstance(obj, dict):
        raise output_error(path, "is not a JSON object")
    return obj


def _level_key(joint: str) -> tuple:
    return (ORDER.index(joint), joint) if joint in ORDER else (len(ORDER), joint)


# --------------------------------------------------------------------------- run folders


def _joint_loads(folder):
    rows = read_output_csv(os.path.join(folder, "joint_loads.csv"), ("frame", "time", "joint", "compression_n",
                                                                "shear_ap_n"), integers=("frame",),
                           numbers=("time", "compression_n", "shear_ap_n"))
    frames = OrderedDict()
    for r in rows:
        f = frames.setdefault(int(r["frame"]), {"time": _num(r["time"]), "loads": {}})
        f["loads"][r["joint"]] = r
    return frames


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def picked_frames(frames: dict) -> tuple[list[int], int | None]:
    """The frames `plot_loads_along_spine` draws — the first, the one of peak L4L5 compression
    and the last, each once, and the last not when its compressions are those of the first
    within 0.5 N (a motion ending where it began would hide the first) — and the peak frame
    (None for one frame)."""
    keys = list(frames)
    picks, peak = [keys[0]], None

    def profile(k):
        return [_num(r["compression_n"]) for _, r in sorted(frames[k]["loads"].items())]

    if len(keys) > 1:
        def comp(k):
            r = frames[k]["loads"].get("L4L5")
            return _num(r["compression_n"]) if r else -np.inf
        peak = max(keys, key=comp)
        for k in (peak, keys[-1]):
            if k not in picks and not (k == keys[-1] and len(profile(k)) == len(profile(keys[0]))
                                       and np.allclose(profile(k), profile(keys[0]), atol=0.5)):
                picks.append(k)
    return picks, peak


def plot_loads_along_spine(frames: dict, path, title: str = "", dpi: float | None = None) -> str:
    """Compression and AP shear (N) per level for the first, peak-L4L5 and last frames."""
    keys = list(frames)
    picks, peak = picked_frames(frames)
    joints = sorted({j for k in picks for j in frames[k]["loads"]}, key=_level_key)
    fig = _figure(7.2, 5.6)
    ax1, ax2 = fig.subplots(1, 2, sharey=True)
    y = np.arange(len(joints))
    for k in picks:
        lo = frames[k]["loads"]
        lab = f"frame {k} (t = {frames[k]['time']:g} s)" + (" peak L4L5" if k == peak else "")
        if k == keys[0] and len(keys) > 1 and keys[-1] not in picks:
            lab += f"; = frame {keys[-1]}"
        ax1.plot([_num(lo[j]["compression_n"]) if j in lo else np.nan for j in joints], y, "o-", label=lab)
        ax2.plot([_num(lo[j]["shear_ap_n"]) if j in lo else np.nan for j in joints], y, "s--", label=lab)
    ax1.set_yticks(y, joints)
    ax1.invert_yaxis()
    ax1.set_xlabel("compression (N)")
    ax2.set_xlabel("AP shear on the upper vertebra (N, + anterior)")
    ax2.axvline(0.0, color="0.7", lw=0.8)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    ax1.legend(fontsize=7, loc="upper right")
    _title(fig, title)
    return _save(fig, path, dpi)


def plot_idp_over_time(frames: dict, path, title: str = "", dpi: float | None = None,
                       jumps: Sequence[float] = ()) -> str:
    """IDP (MPa) of every level with a disc against time (s); a dashed line at each time in
    ``jumps`` (s), where the FDK solution jumped to another branch (F606)."""
    times = [frames[k]["time"] for k in frames]
    joints = sorted({j for k in frames for j, r in frames[k]["loads"].items() if r.get("idp_mpa", "") != ""},
                    key=_level_key)
    fig = _figure(7.0, 4.6)
    ax = fig.subplots()
    for j, colour in zip(joints, _level_colours(joints)):
        vals = [_num(frames[k]["loads"].get(j, {}).get("idp_mpa")) for k in frames]
        lumbar = j.startswith("L") or j == "T12L1"
        ax.plot(times, vals, lw=2.0 if lumbar else 0.9, alpha=1.0 if lumbar else 0.8, color=colour, label=j)
    for t in jumps:
        ax.axvline(t, color="0.3", ls="--", lw=1.0, zorder=0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("intradiscal pressure (MPa)")
    ax.grid(alpha=0.3)
    # beside the axes, in level order top to bottom: inside, 17 levels covered the curves
    ax.legend(fontsize=6, ncol=1 if len(joints) <= 18 else 2, loc="center left", bbox_to_anchor=(1.01, 0.5),
              frameon=False)
    _title(fig, title)
    return _save(fig, path, dpi)


def _groups_from_model(folder) -> dict[str, str]:
    """muscle → group from the model named in the run's manifest (empty if unreadable)."""
    try:
        with open(os.path.join(folder, "manifest.json"), encoding="utf-8") as fh:
            man = json.load(fh)
        src = (man.get("model") or {}).get("source") or ""
        cands = [src, os.path.join(folder, src), os.path.join(os.path.dirname(os.path.abspath(folder)), src)]
        path = next((c for c in cands if c and os.path.isfile(c)), None)
        if path is None:
            return {}
        from spinekit.core.xmlio import load_model

        model = load_model(path)
        return {m.name: (m.group or _prefix_group(m.name)) for m in model.muscles}
    except Exception:  # noqa: BLE001 - plotting must not fail because the model moved
        return {}


def _prefix_group(name: str) -> str:
    """Group guessed from a muscle name: the part before the first level or side token."""
    parts = re.split(r"_", name)
    keep = []
    for p in parts:
        if re.fullmatch(r"([TLCS]\d{1,2}|R\d{1,2}|\d+|[lr]|[A-Z]?\d.*|IVD|VB|TP)", p) and keep:
            break
        keep.append(p)
    return "_".join(keep) or name


def _muscle_rows(folder) -> list[dict]:
    """The rows of a run folder's muscles.csv, checked (X011)."""
    return read_output_csv(os.path.join(folder, "muscles.csv"), ("frame", "time", "muscle", "force_n", "activity"),
                           integers=("frame",), numbers=("time", "force_n", "activity"))


def plot_muscle_activity(folder, path, title: str = "", dpi: float | None = None, rows: list | None = None) -> str:
    """Heat map of activity (f/N) by muscle group and frame: the largest in the group and the
    force-weighted mean Σ(f·a)/Σf, side by side; activities above 1 (R506) are outlined.
    ``rows``: muscles.csv already read (`_muscle_rows`)."""
    rows = _muscle_rows(folder) if rows is None else rows
    # the group written beside each muscle, else the model's (folders written before 2026-12-21), else the name's
    groups = {} if rows and "group" in rows[0] else _groups_from_model(folder)
    frames, names, A, W = group_activity(rows, groups)
    times = {int(r["frame"]): _num(r["time"]) for r in rows}
    fig = _figure(9.0, max(3.0, 0.28 * len(names) + 1.6))
    axs = fig.subplots(1, 2, sharey=True)
    vmax = max(float(np.nanmax(A)) if A.size else 0.0, 1e-6)
    over_any = False
    for ax, M, lab in ((axs[0], A, "max activity in group"), (axs[1], W, "force-weighted mean Σ(f·a)/Σf")):
        im = ax.imshow(M, aspect="auto", cmap="viridis", vmin=0.0, vmax=vmax, interpolation="nearest")
        over = np.argwhere(M > 1.0 + 1e-9)
        for gi, fi in over:  # beyond the muscle's strength (R506): outlined in red
            ax.add_patch(_rectangle(fi, gi))
        over_any = over_any or len(over) > 0
        ax.set_title(lab, fontsize=9)
        _time_axis(ax, frames, times)
        bar = fig.colorbar(im, ax=ax, fraction=0.05, pad=0.02, label="f/N")
        if vmax > 1.0:
            bar.ax.axhline(1.0, color="red", lw=1.2)
    # the set a group belongs to (lumbar:, thoracic:) is kept: two sets name groups alike
    axs[0].set_yticks(range(len(names)), [n.replace(":", ": ") for n in names], fontsize=7)
    _title(fig, title + ("\nred outline: activity above 1 (R506)" if over_any else ""))
    return _save(fig, path, dpi)


def _time_axis(ax, frames: list[int], times: dict[int, float]) -> None:
    """Label a heat map's columns (one per frame) with the task time in s, as the IDP plot's
    axis; at most 12 labels."""
    step = max(1, -(-len(frames) // 12))
    ticks = list(range(0, len(frames), step))
    ax.set_xticks(ticks, [f"{times[frames[i]]:g}" for i in ticks])
    ax.set_xlabel("time (s)")


def group_activity(rows, groups: dict[str, str] | None = None):
    """(frames, group names, max activity (groups, frames), force-weighted mean activity
    Σ(f·a)/Σf (groups, frames)) of muscles.csv ``rows``; a muscle's group is its row's
    ``group``, else ``groups[muscle]``, else its name's prefix."""
    groups = groups or {}
    frames = sorted({int(r["frame"]) for r in rows})
    col = {k: i for i, k in enumerate(frames)}
    gmax = defaultdict(lambda: np.zeros(len(frames)))
    fsum = defaultdict(lambda: np.zeros(len(frames)))
    fasum = defaultdict(lambda: np.zeros(len(frames)))
    for r in rows:
        g = r.get("group") or groups.get(r["muscle"]) or _prefix_group(r["muscle"])
        i = col[int(r["frame"])]
        a, f = _num(r["activity"]), _num(r["force_n"])
        gmax[g][i] = max(gmax[g][i], a)
        fsum[g][i] += f
        fasum[g][i] += f * a
    names = sorted(gmax)
    A = np.array([gmax[g] for g in names]) if names else np.zeros((0, len(frames)))
    W = np.array([np.divide(fasum[g], fsum[g], out=np.zeros(len(frames)), where=fsum[g] > 0) for g in names]) \
        if names else np.zeros((0, len(frames)))
    return frames, names, np.nan_to_num(A), np.nan_to_num(W)


def _rectangle(x: int, y: int):
    from matplotlib.patches import Rectangle

    return Rectangle((x - 0.45, y - 0.45), 0.9, 0.9, fill=False, edgecolor="red", lw=1.2)


def _parameter_text(params) -> str:
    """A batch run's parameters (manifest ``parameters``) as ``name=value, …`` (file units)."""
    if not isinstance(params, dict):
        return ""
    from spinekit.core.batch import format_value

    return ", ".join(f"{k}={format_value(v)}" for k, v in params.items() if k not in ("criterion", "solver"))


def branch_jump_times(man: dict) -> list[float]:
    """Task times (s) of the frames where a run's FDK solution jumped to another equilibrium
    branch: the F606 warnings of its manifest."""
    found = (re.search(r": F606: frame \d+ \(t = ([-+0-9.eE]+) s\)", str(d)) for d in man.get("diagnostics") or ())
    return [float(m.group(1)) for m in found if m]


def run_title(man: dict) -> str:
    """The plots' title of a run from its manifest: model / task (solver, criterion), the grid
    values of a batch run, NOT CONVERGED with the largest residual for a run kept although
    a frame did not converge, and where the FDK solution jumped to another branch (F606)."""
    title = f"{(man.get('model') or {}).get('name', '')} / {(man.get('task') or {}).get('name', '')} " \
            f"({man.get('solver', '')}, {man.get('criterion', '')})"
    params = _parameter_text(man.get("parameters"))
    if params:
        title += "\n" + params
    if man.get("status") == "not-converged":
        res = man.get("max_residual")
        title += "\nNOT CONVERGED" + (f" (max residual {float(res):.3g})" if isinstance(res, (int, float)) else "") \
            + ": not an equilibrium"
    jumps = branch_jump_times(man)
    if jumps:
        title += (f"\nF606: the FDK solution jumps to another equilibrium branch at t = "
                  f"{', '.join(f'{t:g}' for t in jumps)} s")
    return title


def plot_outputs(folder, fmt: str = "png", dpi: float | None = None) -> list[str]:
    """Write the plots of a run folder into it (``fmt``: png, svg or pdf; ``dpi``: the raster
    resolution, default `DPI`); returns the paths written. A run kept although a frame did not
    converge says so in every title (its loads are not an equilibrium)."""
    folder = os.fspath(folder)
    try:
        with open(os.path.join(folder, "manifest.json"), encoding="utf-8") as fh:
            man = json.load(fh)
        title, jumps = run_title(man), branch_jump_times(man)
    except (OSError, ValueError, AttributeError, TypeError, RecursionError):
        title, jumps = "", []
    out = []
    # every input read (and checked, X011) before a plot is written: a bad muscles.csv left the
    # other two plots behind on exit 1
    frames = _joint_loads(folder)
    muscles = _muscle_rows(folder) if os.path.lexists(os.path.join(folder, "muscles.csv")) else None

    loads, activity, idp = (os.path.join(folder, f"{stem}.{fmt}") for stem in PLOT_STEMS)
    if frames:
        out.append(plot_loads_along_spine(frames, loads, title, dpi))
        if len(frames) > 1:
            out.append(plot_idp_over_time(frames, idp, title, dpi, jumps))
    if muscles is not None:
        out.append(plot_muscle_activity(folder, activity, title, dpi, muscles))
    return out


# --------------------------------------------------------------------------- batch folders

#: summary columns drawn by `plot_batch`: (column, axis label)
BATCH_OUTPUTS = (("l4l5_compression_n", "peak L4L5 compression (N)"), ("l4l5_idp_mpa", "peak L4L5 IDP (MPa)"),
                 ("l5s1_compression_n", "peak L5S1 compression (N)"), ("max_activity", "max muscle activity"))


def _with_unit(name: str) -> str:
    """Axis label of grid parameter ``name``: ``flexion (deg)``."""
    from spinekit.core.batch import param_spec

    spec = param_spec(name)
    return f"{name} ({spec.unit})" if spec is not None and spec.unit else name


def is_batch_folder(folder) -> bool:
    """Does ``folder`` hold a batch (``spinekit batch``: summary.csv and batch.json)?"""
    return all(os.path.exists(os.path.join(os.fspath(folder), f)) for f in ("summary.csv", "batch.json"))


def batch_rows(folder) -> tuple[list[dict], list[str]]:
    """The rows of a batch folder's summary.csv that did not fail, each also keyed by grid
    parameter (``row["flexion"]`` = the ``flexion_deg`` cell; batch folders written before
    2026-12-21 named the column after the parameter) and with ``row["not_converged"]`` (a run
    kept although a frame did not converge: status ``not-converged``, or ``skipped`` with
    ``converged`` false), and the grid parameters found."""
    from spinekit.core.batch import summary_column

    folder = os.fspath(folder)
    rows = [r for r in read_output_csv(os.path.join(folder, "summary.csv"), ("status",)) if r.get("status") != "failed"]
    params = _read_json(os.path.join(folder, "batch.json")).get("parameters", [])
    if not isinstance(params, list):
        raise output_error(os.path.join(folder, "batch.json"), "its parameters are not a list")
    column = {p: next((c for c in (summary_column(p), p) if rows and c in rows[0]), None) for p in params}
    columns = [p for p in params if column[p] is not None]
    return [{**r, **{p: r[column[p]] for p in columns},
             "not_converged": r.get("status") == "not-converged" or r.get("converged") == "false"}
            for r in rows], columns


def plot_batch(folder, fmt: str = "png", dpi: float | None = None) -> list[str]:
    """``batch_summary.png`` in a batch folder: each output of summary.csv (peak L4L5 and L5S1
    compression, L4L5 IDP, max activity) against each numeric grid parameter with more than one
    value (one row of panels per parameter), one line per combination of the other columns
    (model, task, criterion, solver, other parameters); failed runs are left out, runs kept
    although a frame did not converge are marked with a red ×  (their loads are not an
    equilibrium). Without such a parameter the outputs are drawn per run, one labelled position
    each. More than 10 lines get markers as well as colours. ``fmt``, ``dpi``: as
    `plot_outputs`. Returns the paths written."""
    from spinekit.core.errors import Diagnostic, SpinekitError

    folder = os.fspath(folder)
    summary = os.path.join(folder, "summary.csv")
    rows, columns = batch_rows(folder)
    outputs = [(c, lab) for c, lab in BATCH_OUTPUTS
               if any(np.isfinite(_num(r.get(c))) for r in rows)]
    if not outputs:
        raise SpinekitError(Diagnostic(summary, 0, "X010", "nothing to plot: no run of the batch has results "
                                       "(every run failed or none has run yet; see the status and error columns)"))
    xs = [c for c in columns if all(np.isfinite(_num(r[c])) for r in rows if r[c] != "")
          and len({r[c] for r in rows if r[c] != ""}) > 1]
    keys = ("model", "task", "criterion", "solver")
    panels = xs or [""]

    def label_of(r, x: str) -> str:
        """What tells ``r``'s line (or, without a numeric x, its position) from the others'."""
        return ", ".join([*(r.get(k, "") for k in keys if len({q.get(k) for q in rows}) > 1),
                          *(f"{c}={r[c]}" for c in columns if c != x and len({q[c] for q in rows}) > 1)])

    fig = _figure(3.2 * max(1, len(outputs)), 2.8 * len(panels) + (1.6 if not xs else 0.6))
    axes = fig.subplots(len(panels), max(1, len(outputs)), squeeze=False)
    for i, x in enumerate(panels):
        groups: dict[str, list[dict]] = OrderedDict()
        for r in (rows if x else []):
            groups.setdefault(label_of(r, x), []).append(r)
        styles = _line_styles(len(groups))
        for j, (col, ylab) in enumerate(outputs):
            ax = axes[i][j]
            if x:
                for (label, rs), (colour, marker) in zip(groups.items(), styles):
                    rs = sorted(rs, key=lambda r: _num(r[x]))
                    xv = [_num(r[x]) for r in rs]
                    ax.plot(xv, [_num(r[col]) for r in rs], "-", marker=marker, color=colour, ms=3, label=label or None)
                    _mark_unconverged(ax, xv, rs, col)
                ax.set_xlabel(_with_unit(x))
            else:  # one position per run, named: the runs differ in model, task, criterion or solver
                xv = list(range(len(rows)))
                ax.plot(xv, [_num(r[col]) for r in rows], "o", ms=4)
                _mark_unconverged(ax, xv, rows, col)
                ax.set_xticks(xv, [label_of(r, "") or r.get("run", "") for r in rows], rotation=60, ha="right",
                              fontsize=6)
                ax.set_xlim(-0.6, len(rows) - 0.4)
            ax.set_ylabel(ylab)
            ax.grid(alpha=0.3)
        if 1 < len(groups) <= 20:
            axes[i][0].legend(fontsize=6)
        elif len(groups) > 20:
            axes[i][0].text(0.02, 0.98, f"{len(groups)} lines (the other parameters' combinations)",
                            transform=axes[i][0].transAxes, va="top", fontsize=6)
    unconverged = sum(r["not_converged"] for r in rows)
    note = f", {unconverged} not converged (red ×: not an equilibrium)" if unconverged else ""
    _title(fig, f"{os.path.basename(os.path.abspath(folder))}: {len(rows)} run(s){note}")
    return [_save(fig, os.path.join(folder, f"batch_summary.{fmt}"), dpi)]


def _line_styles(n: int) -> list[tuple]:
    """(colour, marker) for ``n`` lines: the 10 default colours, with a marker of its own for each
    round of them so that no two lines look alike (up to 80)."""
    from matplotlib import colormaps

    colours = colormaps["tab10"].colors
    markers = "o s ^ D v P X *".split()
    return [(colours[k % 10], markers[(k // 10) % len(markers)]) for k in range(n)]


def _mark_unconverged(ax, xv, rs, col) -> None:
    bad = [k for k, r in enumerate(rs) if r["not_converged"]]
    if bad:
        ax.plot([xv[k] for k in bad], [_num(rs[k][col]) for k in bad], "x", color="red", ms=8, mew=1.5,
                zorder=4)  # explained in the title


# --------------------------------------------------------------------------- validation figures


def plot_idp_scatter(validation, path, title: str = "", dpi: float | None = None) -> str:
    """Predicted against measured IDP (MPa) with the identity line; one labelled point per task
    (format from the path's extension, as `plot_outputs`)."""
    pts = [p for p in validation.points if np.isfinite(p.predicted_mpa)]
    m = np.array([p.measured_mpa for p in pts])
    p = np.array([p.predicted_mpa for p in pts])
    fig = _figure(5.6, 5.2)
    ax = fig.subplots()
    hi = max(float(np.max(m)) if len(m) else 1.0, float(np.max(p)) if len(p) else 1.0) * 1.15
    ax.plot([0, hi], [0, hi], "k--", lw=1, label="identity")
    ax.scatter(m, p, s=40, zorder=3)
    order = sorted(range(len(pts)), key=lambda i: pts[i].measured_mpa)
    for rank, i in enumerate(order):
        pt = pts[i]
        ax.annotate(pt.record.task_id, (pt.measured_mpa, pt.predicted_mpa), textcoords="offset points",
                    xytext=(6, -11 if rank % 2 == 0 else 5), fontsize=7)
    s = validation.stats
    ax.set_xlim(0, hi)
    ax.set_ylim(0, hi)
    ax.set_aspect("equal")
    ax.set_xlabel("measured IDP (MPa)")
    ax.set_ylabel("predicted IDP (MPa)")
    ax.set_title(title or f"R² = {s['r2']:.3f} (identity), r² = {s['pearson_r2']:.3f}, RMSE = {s['rmse']:.3f} MPa, "
                 f"n = {len(pts)}\n{os.path.basename(str(validation.model))}, {validation.solver}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path, dpi)


def ribcage_title(c) -> str:
    """The comparison's title: the largest reduction of thoracic compression and its level, or,
    where the ribcage lowers no level, the smallest increase (it said "reduction -7 %")."""
    red, level = c.max_reduction  # a positive fraction where the ribcage lowers a level
    if red > 0:
        return f"{c.task}: largest reduction {100 * red:.0f} % at {level}"
    return f"{c.task}: no thoracic level lower with the ribcage\n(smallest increase {-100 * red:.0f} % at {level})"


def plot_ribcage_comparison(c, path, title: str = "", dpi: float | None = None) -> str:
    """Compression along the spine with and without ribcage (all levels; thoracic shaded; format
    from the path's extension)."""
    levels = list(c.all_levels) or list(c.levels)
    a = c.all_with if c.all_with is not None else c.with_rc
    b = c.all_without if c.all_without is not None else c.without_rc
    y = np.arange(len(levels))
    fig = _figure(5.8, 5.6)
    ax = fig.subplots()
    ax.plot(a, y, "o-", label=f"with ribcage (CV thoracic {c.cv_with:.2f})")
    ax.plot(b, y, "s--", label=f"without ribcage (CV thoracic {c.cv_without:.2f})")
    th = [i for i, lv in enumerate(levels) if lv in c.levels]
    if th:
        ax.axhspan(min(th) - 0.5, max(th) + 0.5, color="0.93", zorder=0)
    ax.set_yticks(y, levels)
    ax.invert_yaxis()
    ax.set_xlabel("disc compression (N)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title or ribcage_title(c), fontsize=10)
    return _save(fig, path, dpi)
