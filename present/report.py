"""`wgp report`: an HTML and a markdown report of a pipeline run, with matplotlib PNG plots.

A run root ``DIR`` is read through its standard subfolders, each used where present (an explicit path
replaces its subfolder):

=========  ==============  ====================================================================
folder     option          what the report takes from it
=========  ==============  ====================================================================
data/      ``data``        label dataset (`wgp label`): positive rates per distance × angle bin
main/      ``ckpt``        model run (`wgp train`): test metrics, ROC and reliability per head
exec/      ``exec_dir``    exec-sim run (`wgp exec-sim`): outcomes, label agreement, e_t / e_R
table1/    ``compare``     compare run (`wgp compare`): table1.csv, Succ@K bars, Table 1
table2/    ``ablate``      ablation run (`wgp ablate`): table2.csv, Table 2
=========  ==============  ====================================================================

A missing subfolder, or one that cannot be read, is skipped with a line saying so; an explicit path that
cannot be read is an error, and so is a run with nothing to report. The ROC and reliability curves score
the model's test routes of its own dataset (``data``, else ``data/``, else the path in its run.json); a
dataset with another manifest is not used for them.

Output ``OUT`` (default ``DIR/report``): ``report.html`` (one file to send: its images are embedded as data
URIs), ``report.md`` and the PNGs it links, built in
a temporary folder beside ``OUT`` and renamed into place, so a failed run leaves no partial report. An
existing ``OUT`` is replaced only if it is empty or holds a report.
"""

import base64
import csv
import html
import itertools
import math
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wgp.dataset import TARGET_SETS
from wgp.runs import file_sha256
from wgp.errors import InputError, WgpError

__all__ = ["REPORT_HTML", "REPORT_MD", "SUBFOLDERS", "ReportSources", "build_report", "find_sources"]

SUBFOLDERS = {"data": "data", "ckpt": "main", "exec_dir": "exec", "compare": "table1", "ablate": "table2"}
"""Source -> its standard subfolder of a run root."""
REPORT_HTML, REPORT_MD = "report.html", "report.md"
_OPTIONS = {"data": "--data", "ckpt": "--ckpt", "exec_dir": "--exec", "compare": "--compare", "ablate": "--ablate"}
_LABEL_SETS = {k: TARGET_SETS[k] for k in ("paper", "gt")}  # the paper's two label sets
_HEADS = ("ik", "col")
_RELIABILITY_BINS = 15  # as `wgp.train.head_metrics`' ECE
_DEFAULT_TOL = (0.02, math.radians(10.0))  # executed success: position (m), angle (rad) (`sims.executor.ExecConfig`)
_DPI = 100


@dataclass(frozen=True)
class ReportSources:
    """The inputs of a report: a path (or None) per source, which of them were given explicitly, and a line
    for each standard subfolder that is missing."""

    data: Path | None = None
    ckpt: Path | None = None
    exec_dir: Path | None = None
    compare: Path | None = None
    ablate: Path | None = None
    explicit: frozenset = frozenset()
    missing: tuple = ()

    def any(self) -> bool:
        return any(getattr(self, k) is not None for k in SUBFOLDERS)


def find_sources(run=None, **explicit) -> ReportSources:
    """The report's inputs: each explicit path (keyword `data`, `ckpt`, `exec_dir`, `compare`, `ablate`), else
    the run root's standard subfolder (`SUBFOLDERS`) where it exists.

    Raises:
        InputError: an explicit path does not exist, or `run` exists and is not a directory.
    """
    bad = sorted(set(explicit) - set(SUBFOLDERS))
    if bad:
        raise InputError(f"unknown report sources {bad}; expected {sorted(SUBFOLDERS)}")
    run = None if run is None else Path(run)
    if run is not None and run.exists() and not run.is_dir():
        raise InputError(f"--run {run} is not a directory")
    paths, given, missing = {}, set(), []
    for key, sub in SUBFOLDERS.items():
        p = explicit.get(key)
        if p is not None:
            p = Path(p)
            if not p.exists():
                raise InputError(f"{_OPTIONS[key]} {p} does not exist")
            paths[key] = p
            given.add(key)
        elif run is not None and (run / sub).is_dir():
            paths[key] = run / sub
        else:
            paths[key] = None
            if run is not None:
                missing.append(f"{sub}/: not in {run}")
    return ReportSources(**paths, explicit=frozenset(given), missing=tuple(missing))


# ---- formatting -----------------------------------------------------------------------------------

def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _num(v, fmt: str = ".3f") -> str:
    return format(v, fmt) if _finite(v) else "–"


def _pct(v, digits: int = 0) -> str:
    return f"{100 * v:.{digits}f} %" if _finite(v) else "–"


def _float(s):
    """A CSV cell as a float (None where empty or not a number)."""
    try:
        v = float(s)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# ---- the document ---------------------------------------------------------------------------------

@dataclass
class _Section:
    title: str
    blocks: list = field(default_factory=list)  # ("text", s) | ("table", caption, header, rows) | ("figure", file, title, caption)
    files: list = field(default_factory=list)


class _Report:
    """Sections and skip lines of a report being built into the folder `tmp`."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.sections: list[_Section] = []
        self.skipped: list[str] = []
        self.throughput: list[tuple[str, str, str]] = []  # (what, figure, source)

    def figure(self, sec: _Section, fig, name: str, title: str, caption: str) -> None:
        """Save a matplotlib figure (titled `title`) as `name`.png with a one-line caption."""
        import matplotlib.pyplot as plt

        file = f"{name}.png"
        sec.files.append(file)
        try:
            fig.savefig(self.tmp / file, dpi=_DPI)
        finally:
            plt.close(fig)
        sec.blocks.append(("figure", file, title, caption))

    def section(self, title: str, build, path: Path, *args, explicit: bool, what: str) -> None:
        """Build a section with `build(self, section, path, *args)`. An unreadable input (a WgpError, or a KeyError /
        ValueError / TypeError / OSError of a malformed file) skips it with a line, or is raised (as an InputError
        where not a WgpError) where the input was given explicitly. A section that adds nothing is dropped."""
        sec = _Section(title)
        try:
            build(self, sec, path, *args)
        except (WgpError, KeyError, ValueError, TypeError, OSError) as e:  # an unreadable input, not a crash
            for f in sec.files:
                (self.tmp / f).unlink(missing_ok=True)
            if isinstance(e, WgpError):
                msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            else:
                msg = f"{path} cannot be read ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
            if explicit:
                raise e if isinstance(e, WgpError) else InputError(f"{what}: {msg}") from None
            self.skipped.append(f"{what}: {msg}")
            return
        if sec.blocks:
            self.sections.append(sec)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ---- labels ---------------------------------------------------------------------------------------

def _bin_labels(edges, scale: float, fmt: str) -> list[str]:
    e = [scale * float(x) for x in edges]
    if not e:
        return ["all"]
    return [f"< {e[0]:{fmt}}", *(f"{a:{fmt}}–{b:{fmt}}" for a, b in itertools.pairwise(e)), f"≥ {e[-1]:{fmt}}"]


def _bin_rates(y: np.ndarray, d: np.ndarray, a: np.ndarray, nd: int, na: int) -> tuple[np.ndarray, np.ndarray]:
    """(nd, na) positive rate over the known (0/1) rows of each bin (NaN where none) and the known counts."""
    y = np.asarray(y, np.float64)
    known = (y == 0) | (y == 1)
    flat = d.astype(np.int64) * na + a.astype(np.int64)
    ok = known & (d >= 0) & (d < nd) & (a >= 0) & (a < na)
    count = np.bincount(flat[ok], minlength=nd * na).reshape(nd, na)
    pos = np.bincount(flat[ok], weights=(y[ok] == 1).astype(np.float64), minlength=nd * na).reshape(nd, na)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, pos / np.maximum(count, 1), np.nan), count


def _labels_section(rep: _Report, sec: _Section, data: Path) -> None:
    from wgp.dataset import open_dataset

    ds = open_dataset(data)
    m = ds.manifest
    cols = ds.to_numpy(["dist_bin", "ang_bin", *(c for pair in _LABEL_SETS.values() for c in pair)])
    n = len(cols["dist_bin"])
    if n == 0:
        raise InputError(f"{data} has no rows")
    d_edges, a_edges = m.get("bins", {}).get("distance_edges", []), m.get("bins", {}).get("angle_edges", [])
    d_labels, a_labels = _bin_labels(d_edges, 1.0, ".2f"), _bin_labels(a_edges, 180.0 / math.pi, ".0f")
    nd, na = len(d_labels), len(a_labels)
    d, a = cols["dist_bin"].astype(np.int64), cols["ang_bin"].astype(np.int64)
    sec.blocks.append(("text", f"{n:,} candidates in {data} (preset {m.get('preset') or '–'}, labeller "
                               f"{m.get('labeller', '–')} v{m.get('labeller_version', '–')}), binned by distance d "
                               f"(edges {', '.join(f'{x:.2f}' for x in d_edges) or 'none'} m) and orientation change θ "
                               f"(edges {', '.join(f'{math.degrees(x):.0f}' for x in a_edges) or 'none'}°)."))
    rows = []
    plt = _plt()
    for name, (ik, col) in _LABEL_SETS.items():
        rates = {h: _bin_rates(cols[c], d, a, nd, na) for h, c in zip(_HEADS, (ik, col))}
        if all(c.sum() == 0 for _, c in rates.values()):
            rep.skipped.append(f"{name} label heat map: {data} has no known {ik} / {col} labels")
            continue
        for h, c in zip(_HEADS, (ik, col)):
            y = np.asarray(cols[c], np.float64)
            known = (y == 0) | (y == 1)
            rows.append([name, c, f"{int(known.sum()):,}", _pct(float(y[known].mean()) if known.any() else math.nan, 1),
                         _pct(float(1 - known.mean()), 1)])
        fig, axes = plt.subplots(1, 2, figsize=(4.2 + 1.6 * na, 1.2 + 0.9 * nd), constrained_layout=True)
        for ax, h, c in zip(axes, _HEADS, (ik, col)):
            rate, count = rates[h]
            im = ax.imshow(np.ma.masked_invalid(rate), cmap="viridis", vmin=0.0, vmax=1.0, origin="lower", aspect="auto")
            for i in range(nd):
                for j in range(na):
                    txt = "no rows" if count[i, j] == 0 else f"{rate[i, j]:.2f}\nn={count[i, j]:,}"
                    ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                            color="black" if count[i, j] and rate[i, j] > 0.6 else "white" if count[i, j] else "gray")
            ax.set_xticks(range(na), a_labels)
            ax.set_yticks(range(nd), d_labels)
            ax.set_xlabel("orientation change θ (deg)")
            if h == _HEADS[0]:
                ax.set_ylabel("pick-to-place distance d (m)")
            ax.set_title(f"{h.upper()}: {c}")
        fig.colorbar(im, ax=axes, label="positive rate (fraction of known rows)")
        title = f"Label positive rate per bin, {name} label set"
        fig.suptitle(title)
        rep.figure(sec, fig, f"labels_{name}", title,
                   f"Share of feasible (= 1) {ik} and {col} labels per distance × orientation-change bin over the known "
                   f"rows (−1 = unknown left out); n = known rows per cell.")
    sec.blocks.insert(1, ("table", "Positive rate of each target over its known rows.",
                          ["label set", "column", "known rows", "positive rate", "unknown"], rows))
    timed = [s for s in m.get("shards", []) if _finite(s.get("label_seconds")) and s["label_seconds"] > 0]
    if timed:
        rate = sum(s["rows"] for s in timed) / sum(s["label_seconds"] for s in timed)
        rep.throughput.append(("labelling", f"{rate:,.0f} labels/s per worker process ({len(timed)} shards timed)",
                               f"{data}/manifest.json"))
    else:
        rep.throughput.append(("labelling", "not recorded in the manifest (`wgp label` prints it)", f"{data}/manifest.json"))


# ---- model ----------------------------------------------------------------------------------------

def _roc(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(fpr, tpr) of scores p against bool targets t, one point per distinct threshold (ties together)."""
    order = np.argsort(-p, kind="stable")
    p, t = p[order], t[order]
    last = np.r_[np.flatnonzero(np.diff(p)), len(p) - 1]  # the last row of each run of equal scores
    tp = np.cumsum(t)[last]
    fp = (last + 1) - tp
    pos, neg = max(int(t.sum()), 1), max(int((~t).sum()), 1)
    return np.r_[0.0, fp / neg], np.r_[0.0, tp / pos]


def _reliability(p: np.ndarray, t: np.ndarray, bins: int = _RELIABILITY_BINS):
    """(mean predicted, observed frequency, count) of each non-empty equal-width probability bin."""
    b = np.minimum((p * bins).astype(np.int64), bins - 1)
    count = np.bincount(b, minlength=bins)
    mean_p = np.bincount(b, weights=p, minlength=bins)
    freq = np.bincount(b, weights=t.astype(np.float64), minlength=bins)
    ok = count > 0
    return mean_p[ok] / count[ok], freq[ok] / count[ok], count[ok]


def _model_dataset(ckpt: Path, info: dict, data: Path | None) -> tuple[Path | None, str]:
    """(the dataset to score the test routes on, or None, and why not)."""
    want = info.get("dataset", {}).get("manifest_sha256")
    stored = info.get("dataset", {}).get("path")
    for cand in (data, Path(stored) if stored else None):
        if cand is not None and (cand / "manifest.json").is_file() and (want is None or file_sha256(cand / "manifest.json") == want):
            return cand, ""
    where = ", ".join(str(c) for c in (data, stored) if c is not None) or "none given"
    return None, f"ROC and reliability curves: the model's own dataset is not available ({where}: another or no manifest)"


def _model_section(rep: _Report, sec: _Section, ckpt: Path, data: Path | None) -> None:
    from wgp.dataset import open_dataset
    from wgp.train import head_metrics, load_model, score

    model, info = load_model(ckpt)
    feat, tcols = info.get("feature", {}), info.get("target_columns", ["y_ik", "y_col"])
    sec.blocks.append(("text", f"Model run {ckpt}: variant {feat.get('variant', '–')}, rotation {feat.get('rotation', '–')}, "
                               f"targets {info.get('target', '–')} ({' / '.join(tcols)}), best epoch {info.get('best_epoch', '–')} "
                               f"of {len(info.get('history', []))}; route-disjoint split rows "
                               + ", ".join(f"{k} {v:,}" for k, v in info.get("split_rows", {}).items()) + "."))
    tm = info.get("test_metrics", {})
    sec.blocks.append(("table", "Test-split metrics per head (run.json; threshold 0.5, unknown targets left out).",
                       ["head", "rows", "positives", "accuracy", "balanced acc.", "AUROC", "precision", "recall", "ECE"],
                       [[h.upper(), f"{tm[h].get('n', 0):,}", f"{tm[h].get('positives', 0):,}",
                         *(_num(tm[h].get(k)) for k in ("accuracy", "balanced_accuracy", "auroc", "precision", "recall", "ece"))]
                        for h in _HEADS if h in tm]))
    hist = info.get("history", [])
    seconds = sum(float(h.get("seconds", 0.0)) for h in hist)
    train_rows = info.get("split_rows", {}).get("train")
    if hist and seconds > 0 and train_rows:
        rep.throughput.append(("training", f"{train_rows * len(hist) / seconds:,.0f} samples/s "
                               f"({len(hist)} epochs of {train_rows:,} rows in {seconds:,.0f} s)", f"{ckpt}/run.json history"))
    else:
        rep.throughput.append(("training", "no epoch timings in run.json", f"{ckpt}/run.json"))
    ds_path, why = _model_dataset(ckpt, info, data)
    if ds_path is None:
        rep.skipped.append(why)
        return
    try:
        cols = open_dataset(ds_path).to_numpy(["route_id", "T_W_Oi", "T_Oi_G", "T_W_Of", "meta", *tcols])
    except WgpError as e:
        rep.skipped.append(f"ROC and reliability curves: {e}")
        return
    rows = np.flatnonzero(np.isin(cols["route_id"], (info.get("split_routes") or {}).get("test", [])))
    if rows.size == 0:
        rep.skipped.append(f"ROC and reliability curves: {ds_path} has no rows on the model's test routes")
        return
    probs = score(model, info, *(cols[k][rows] for k in ("T_W_Oi", "T_Oi_G", "T_W_Of", "meta")))
    plt = _plt()
    for h, c, p in zip(_HEADS, tcols, probs):
        y = np.asarray(cols[c][rows], np.float64)
        known = (y == 0) | (y == 1)
        p, t = np.asarray(p, np.float64)[known], y[known] == 1
        if not (0 < t.sum() < len(t)):
            rep.skipped.append(f"{h.upper()} ROC: the test split's known {c} targets are all of one class")
            continue
        met = head_metrics(p, t.astype(np.int8))
        fpr, tpr = _roc(p, t)
        mp, freq, _ = _reliability(p, t)
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.4), constrained_layout=True)
        ax1.plot(fpr, tpr, lw=2, label=f"model (AUROC {met['auroc']:.3f})")
        ax1.plot([0, 1], [0, 1], "--", color="gray", lw=1, label="chance")
        ax1.set(xlim=(0, 1), ylim=(0, 1.01), xlabel="false positive rate (fraction of infeasible)",
                ylabel="true positive rate (fraction of feasible)", title="ROC")
        ax1.legend(loc="lower right")
        ax2.plot([0, 1], [0, 1], "--", color="gray", lw=1, label="perfect calibration")
        ax2.plot(mp, freq, "o-", lw=2, label=f"model (ECE {met['ece']:.3f})")
        ax2.set(xlim=(0, 1), ylim=(0, 1.01), xlabel="mean predicted probability (fraction)",
                ylabel="observed feasible frequency (fraction)", title=f"Reliability ({_RELIABILITY_BINS} bins)")
        ax2.legend(loc="upper left")
        title = f"{h.upper()} head ({c}) on the test split"
        fig.suptitle(title)
        rep.figure(sec, fig, f"model_{h}", title,
                   f"ROC curve and reliability diagram of p_{h} on the {len(t):,} known-target rows of the model's "
                   f"held-out test routes ({int(t.sum()):,} feasible): AUROC {met['auroc']:.4f}, ECE {met['ece']:.4f}.")


# ---- executed simulation --------------------------------------------------------------------------

def _exec_section(rep: _Report, sec: _Section, exec_dir: Path) -> None:
    from sims.exec_sim import label_agreement, read_exec_results
    from sims.executor import FAILURES
    from wgp.runs import EXEC_FORMAT, EXEC_MANIFEST, read_run_manifest

    res = read_exec_results(exec_dir)
    n = len(res["candidate_id"])
    cfg = read_run_manifest(exec_dir, EXEC_MANIFEST, EXEC_FORMAT).get("identity", {}).get("exec_config", {})
    tol_t, tol_R = float(cfg.get("position_tol", _DEFAULT_TOL[0])), float(cfg.get("angle_tol", _DEFAULT_TOL[1]))
    success = res["success"].astype(bool)
    gate = res["gate"].astype(bool)
    plan = res["plan"].astype(bool)
    rows = [["candidates", f"{n:,}"], ["success", f"{_pct(success.mean(), 1)} ({int(success.sum()):,})"],
            ["IK gate passed", _pct(gate.mean(), 1)], ["planner solved (of gated)", _pct(plan[gate].mean() if gate.any() else math.nan, 1)]]
    rows += [[f"failure: {f}", f"{int((res['failure'] == f).sum()):,}"] for f in FAILURES if f != "none"]
    sec.blocks.append(("table", f"Outcomes of the exec-sim run {exec_dir}.", ["what", "value"], rows))
    sec.blocks.append(("table", "Agreement of each stored label set with the executed outcomes (accuracy; IK label vs gate "
                                "and planner success, COL label vs no executed collision where physics ran, both vs success).",
                       ["label set", "IK label", "COL label", "IK", "COL", "success", "rows (IK / COL / success)"],
                       [[r["label_set"], r["ik_label"], r["col_label"], _num(r["ik_accuracy"]), _num(r["col_accuracy"]),
                         _num(r["success_accuracy"]), f"{r['ik_rows']:,} / {r['col_rows']:,} / {r['success_rows']:,}"]
                        for r in label_agreement(res)]))
    ok = success & np.isfinite(res["e_t"]) & np.isfinite(res["e_R"])
    if ok.any():
        plt = _plt()
        from matplotlib.ticker import MaxNLocator

        e_t, e_R = 1000.0 * res["e_t"][ok], np.degrees(res["e_R"][ok])
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for ax, v, tol, unit, what in ((ax1, e_t, 1000.0 * tol_t, "mm", "position error e_t"),
                                       (ax2, e_R, math.degrees(tol_R), "deg", "orientation error e_R")):
            ax.hist(v, bins=30, range=(0.0, 1.05 * max(tol, float(v.max()))), color="tab:blue", edgecolor="white")
            ax.axvline(tol, color="tab:red", ls="--", lw=2, label=f"tolerance {tol:.0f} {unit}")
            ax.set(xlabel=f"{what} ({unit})", ylabel="successful candidates (count)",
                   title=f"{what}: median {np.median(v):.2f} {unit}")
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts: no fractional ticks
            ax.legend()
        title = f"Final object pose error of the {int(ok.sum()):,} executed successes"
        fig.suptitle(title)
        rep.figure(sec, fig, "exec_errors", title,
                   f"Distance and angle between the settled object and its target pose ᵂT_Of over the successful "
                   f"candidates, with the success tolerances ({1000 * tol_t:.0f} mm, {math.degrees(tol_R):.0f}°).")
    else:
        rep.skipped.append(f"e_t / e_R histograms: {exec_dir} has no executed success")
    plan_t, phys_t, sim_t = (res[k].astype(np.float64) for k in ("planning_time", "physics_time", "sim_time"))
    busy = plan_t.sum() + phys_t.sum()
    if busy > 0:
        rep.throughput.append(("exec-sim, per worker", f"{60.0 * n / busy:,.1f} candidates/min (planning + physics; "
                               "the batched IK gate is not timed per candidate)", f"{exec_dir}/results"))
        rep.throughput.append(("exec-sim time split", f"gate: not recorded per candidate; planning {plan_t.sum():,.1f} s "
                               f"({plan_t.sum() / busy:.0%}); physics {phys_t.sum():,.1f} s ({phys_t.sum() / busy:.0%})",
                               f"{exec_dir}/results"))
        if phys_t.sum() > 0:
            rep.throughput.append(("physics", f"{sim_t.sum() / phys_t.sum():.2f} × real time ({sim_t.sum():,.0f} s simulated "
                                   f"in {phys_t.sum():,.0f} s)", f"{exec_dir}/results"))


# ---- Table 1 and Table 2 --------------------------------------------------------------------------

def _read_csv(path: Path, need: tuple, what: str) -> list[dict]:
    if not path.is_file():
        raise InputError(f"{path} is missing (the {what} run has not finished?)")
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"{path} cannot be read: {e}") from None
    if not rows or any(k not in rows[0] for k in need):
        raise InputError(f"{path} is not a {what} table (needs columns {', '.join(need)})")
    return rows


def _csv_path(p: Path, name: str) -> Path:
    return p if p.is_file() else p / name


def _table1_section(rep: _Report, sec: _Section, compare: Path) -> None:
    path = _csv_path(compare, "table1.csv")
    rows = _read_csv(path, ("method", "measure", "succ@1", "succ@1_lo", "succ@1_hi", "fail", "trials"), "`wgp compare` table1")
    K = 1
    while f"succ@{K + 1}" in rows[0]:
        K += 1
    keys = [*(f"succ@{k}" for k in range(1, K + 1)), "fail"]
    n = int(float(rows[0]["trials"]))
    measures = list(dict.fromkeys(r["measure"] for r in rows))
    names = {"paper": "paper's Succ@K (gate + planner)", "executed": "executed physics success (ours)"}
    header = ["method", "measure", *(f"Succ@{k}" for k in range(1, K + 1)), "Fail", "calls to 1st success",
              "planning s to 1st success", "collision", "drop", "e_t (mm)", "e_R (°)"]
    table = []
    for r in rows:
        cell = lambda k: f"{_pct(_float(r[k]))} ({_pct(_float(r[k + '_lo']))}–{_pct(_float(r[k + '_hi']))})"  # noqa: E731
        e_t = _float(r.get("e_t"))
        table.append([r["method"], names.get(r["measure"], r["measure"]), *(cell(k) for k in keys),
                      _num(_float(r.get("calls_to_first_success")), ".2f"), _num(_float(r.get("planning_s_to_first_success")), ".2f"),
                      _pct(_float(r.get("planned_collision_rate")), 1), _pct(_float(r.get("drop_rate")), 1),
                      _num(None if e_t is None else 1000 * e_t, ".1f"), _num(_float(r.get("e_R_deg")), ".2f")])
    paper = {r["method"]: [_float(r.get(f"paper_{k}")) for k in keys] for r in rows}
    for m, vals in paper.items():
        if any(v is not None for v in vals):
            table.append([f"{m} (paper)", "paper's Table 1", *(_pct(v) for v in vals), *["–"] * 6])
    sec.blocks.append(("table", f"Table 1, {n} trials: share of trials first solved at attempt k, and failed, with 95 % Wilson "
                                f"intervals, counted the paper's way and ours ({path}); the paper's Table 1 in the rows "
                                "marked (paper).", header, table))
    plt = _plt()
    fig, axes = plt.subplots(1, len(measures), figsize=(6.0 * len(measures), 4.4), constrained_layout=True, sharey=True,
                             squeeze=False)
    colors = {"baseline": "tab:orange", "model": "tab:blue", "model_free": "tab:green"}
    x = np.arange(len(keys))
    for ax, measure in zip(axes[0], measures):
        series = [(r["method"], [_float(r[k]) for k in keys], [(_float(r[k + "_lo"]), _float(r[k + "_hi"])) for k in keys], None)
                  for r in rows if r["measure"] == measure]
        series += [(f"{m} (paper)", vals, None, "//") for m, vals in paper.items() if any(v is not None for v in vals)]
        series.sort(key=lambda s: s[0])
        width = 0.8 / max(len(series), 1)
        for i, (name, vals, ci, hatch) in enumerate(series):
            v = np.array([np.nan if a is None else 100 * a for a in vals])
            err = None if ci is None else np.abs(np.array([[100 * lo, 100 * hi] for lo, hi in ci]).T - np.nan_to_num(v))
            bars = ax.bar(x + (i - (len(series) - 1) / 2) * width, np.nan_to_num(v), width, label=name, hatch=hatch, yerr=err,
                          capsize=2, color=colors.get(name.split(" ")[0], "tab:gray"), alpha=0.55 if hatch else 1.0,
                          edgecolor="black")
            ax.bar_label(bars, labels=["" if math.isnan(a) else f"{a:.0f}" for a in v], fontsize=7, padding=6 if ci else 1)
        ax.set_xticks(x, [f"Succ@{k}" for k in range(1, K + 1)] + ["Fail"])
        ax.set(xlabel="first success at attempt k (or none in the budget)", title=names.get(measure, measure))
        ax.set_ylim(0, 110)
        ax.legend(ncols=2, fontsize=8, loc="upper right")
    axes[0][0].set_ylabel("share of trials (%)")
    title = f"Succ@K: model vs per-face random baseline, {n} trials, {K} attempts"
    fig.suptitle(title)
    rep.figure(sec, fig, "succ_at_k", title,
               f"Share of the {n} trials whose first success came at attempt k, and of trials with none, with 95 % Wilson "
               "intervals; left the paper's measure (gate and planner success), right ours (executed physics success). "
               "Hatched bars are the paper's Table 1.")


def _table2_section(rep: _Report, sec: _Section, ablate: Path) -> None:
    path = _csv_path(ablate, "table2.csv")
    rows = _read_csv(path, ("run", "ik", "col", "paper_ik", "paper_col"), "`wgp ablate` table2")
    header = ["run", "IK", "paper IK", "COL", "paper COL", "traj IK", "paper traj IK", "traj COL", "paper traj COL"]
    keys = ["ik", "paper_ik", "col", "paper_col", "trajectory_ik", "paper_trajectory_ik", "trajectory_col", "paper_trajectory_col"]
    sec.blocks.append(("table", f"Table 2: label-set accuracy on the route-disjoint test split and trajectory-set accuracy on "
                                f"executed candidates (– where not run), next to the paper's Table 2 ({path}).", header,
                       [[r["run"], *(_num(_float(r.get(k))) for k in keys)] for r in rows]))


# ---- rendering ------------------------------------------------------------------------------------

_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}figure{margin:1em 0 2em}
img{max-width:100%;border:1px solid #eee}figcaption{color:#444;font-size:.95em;margin-top:.3em}
caption{caption-side:top;text-align:left;color:#444;padding-bottom:.3em}.skipped{color:#8a5a00}"""


def _md_cell(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def _render(rep: _Report, title: str, sources: list[str]) -> tuple[str, str]:
    e = html.escape
    h = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{e(title)}</title>",
         f"<style>{_CSS}</style></head><body>", f"<h1>{e(title)}</h1>", "<ul>", *(f"<li>{e(s)}</li>" for s in sources), "</ul>"]
    md = [f"# {title}", "", *(f"- {s}" for s in sources), ""]
    if rep.skipped:
        h += ['<p class="skipped">Skipped:</p>', '<ul class="skipped">', *(f"<li>{e(s)}</li>" for s in rep.skipped), "</ul>"]
        md += ["Skipped:", "", *(f"- {s}" for s in rep.skipped), ""]
    for sec in rep.sections:
        h.append(f"<h2>{e(sec.title)}</h2>")
        md += [f"## {sec.title}", ""]
        for b in sec.blocks:
            if b[0] == "text":
                h.append(f"<p>{e(b[1])}</p>")
                md += [b[1], ""]
            elif b[0] == "table":
                _, caption, header, rows = b
                h += ["<table>", f"<caption>{e(caption)}</caption>",
                      "<tr>" + "".join(f"<th>{e(str(c))}</th>" for c in header) + "</tr>",
                      *("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in rows), "</table>"]
                md += [caption, "", "| " + " | ".join(_md_cell(c) for c in header) + " |", "|---" * len(header) + "|",
                       *("| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows), ""]
            else:
                _, file, ftitle, caption = b
                data = base64.b64encode((rep.tmp / file).read_bytes()).decode("ascii")
                h += ["<figure>", f'<img src="data:image/png;base64,{data}" alt="{e(ftitle)}" data-file="{e(file)}">',
                      f"<figcaption>{e(caption)}</figcaption>", "</figure>"]
                md += [f"![{ftitle}]({file})", "", f"*{caption}*", ""]
    h.append("</body></html>")
    return "\n".join(h) + "\n", "\n".join(md)


# ---- the report -----------------------------------------------------------------------------------

def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / REPORT_HTML).is_file())):
        raise InputError(f"--out {out} exists and is not a report directory; choose a new or empty one")


def _install(tmp: Path, out: Path) -> None:
    """Move the finished report folder `tmp` to `out`, replacing an older report there."""
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
        old.rmdir()
        out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(out)


def build_report(run=None, *, data=None, ckpt=None, exec_dir=None, compare=None, ablate=None, out=None) -> dict:
    """Write the report of the run root `run` (and/or the explicit inputs) to `out` (see the module docstring).

    Args:
        run: run root whose data/, main/, exec/, table1/, table2/ subfolders are used where present.
        data, ckpt, exec_dir, compare, ablate: explicit inputs (a label dataset, a model run, an exec-sim run,
            a compare run or its table1.csv, an ablate run or its table2.csv); each replaces its subfolder.
        out: output folder (default run/report).

    Returns:
        {"out", "html", "markdown" (paths), "figures" (PNG names), "tables" (count), "skipped" (lines),
        "sections" (titles)}.

    Raises:
        InputError: nothing to report, an explicit input cannot be read, or `out` holds something else.
    """
    src = find_sources(run, data=data, ckpt=ckpt, exec_dir=exec_dir, compare=compare, ablate=ablate)
    if not src.any():
        if run is None:
            where = "no input given"
        elif not Path(run).exists():
            where = f"{run} does not exist"
        else:
            where = f"{run} holds none of {', '.join(f'{s}/' for s in SUBFOLDERS.values())}"
        raise InputError(f"nothing to report: {where} (or pass --data / --ckpt / --exec / --compare / --ablate)")
    if out is None:
        if run is None:
            raise InputError("--out is needed when no --run is given")
        out = Path(run) / "report"
    out = Path(out)
    _check_out(out)
    made_parent = not out.parent.exists()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        tmp.chmod(0o755)  # mkdtemp's 0700 would outlive the rename
        rep = _Report(tmp)
        rep.skipped += list(src.missing)
        ex = src.explicit
        if src.data is not None:
            rep.section("Labels", _labels_section, src.data, explicit="data" in ex, what="labels")
        if src.ckpt is not None:
            rep.section("Model", _model_section, src.ckpt, src.data, explicit="ckpt" in ex, what="model")
        if src.exec_dir is not None:
            rep.section("Executed simulation", _exec_section, src.exec_dir, explicit="exec_dir" in ex,
                        what="exec-sim")
        if src.compare is not None:
            rep.section("Table 1: model vs baseline", _table1_section, src.compare, explicit="compare" in ex,
                        what="Table 1")
        if src.ablate is not None:
            rep.section("Table 2: ablations", _table2_section, src.ablate, explicit="ablate" in ex,
                        what="Table 2")
        if not rep.sections:
            raise InputError("nothing could be reported: " + "; ".join(rep.skipped))
        if rep.throughput:
            sec = _Section("Throughput")
            sec.blocks.append(("table", "Throughput figures recorded by the run's stages.", ["stage", "figure", "source"],
                               [list(r) for r in rep.throughput]))
            rep.sections.append(sec)
        title = f"wgp report: {run if run is not None else out}"
        sources = [f"{_OPTIONS[k].lstrip('-')}: {getattr(src, k)}" for k in SUBFOLDERS if getattr(src, k) is not None]
        sources.append(f"written {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}")
        page, md = _render(rep, title, sources)
        (tmp / REPORT_HTML).write_text(page, encoding="utf-8")
        (tmp / REPORT_MD).write_text(md, encoding="utf-8")
        _install(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if made_parent and out.parent.is_dir() and not any(out.parent.iterdir()):
            out.parent.rmdir()
        raise
    figures = [b[1] for s in rep.sections for b in s.blocks if b[0] == "figure"]
    return {"out": out, "html": out / REPORT_HTML, "markdown": out / REPORT_MD, "figures": figures,
            "tables": sum(b[0] == "table" for s in rep.sections for b in s.blocks), "skipped": list(rep.skipped),
            "sections": [s.title for s in rep.sections]}


def plot_reach(reach, span, path, *, threshold: float = 0.5) -> None:
    """The reach map of `wgp.reach` as a PNG at `path`: each candidate cell coloured by its score, the kept span outlined."""
    from matplotlib.patches import Rectangle

    from wgp.runs import atomic_file

    plt = _plt()
    cfg = reach.scene_config
    sx, sy = cfg.pedestal_size
    fig, ax = plt.subplots(figsize=(7.5, 5.2), constrained_layout=True)
    cmap = plt.get_cmap("RdYlGn")
    for (x, y, _), s, r in zip(reach.centers, reach.score, reach.pick_rate):
        ax.add_patch(Rectangle((y - sy / 2, x - sx / 2), sy, sx, facecolor=cmap(float(s)), edgecolor="white"))
        ax.text(y, x, f"{100 * s:.0f} %\n{np.hypot(x, y):.2f} m", ha="center", va="center", fontsize=7,
                fontweight="bold" if s >= threshold else "normal")
    (x0, x1), (y0, y1) = span
    ax.add_patch(Rectangle((y0, x0), y1 - y0, x1 - x0, fill=False, edgecolor="black", linewidth=2.5, label="reachable span"))
    fx0, fx1, fy0, fy1 = cfg.base_footprint
    ax.add_patch(Rectangle((fy0, fx0), fy1 - fy0, fx1 - fx0, facecolor="0.3", label="robot base"))
    (wx0, wx1), (wy0, wy1) = cfg.workspace_x, cfg.workspace_y
    ax.set(xlim=(wy1 + 0.02, wy0 - 0.02), ylim=(wx1 + 0.02, min(wx0, fx0) - 0.02), aspect="equal",
           xlabel="world y (m)", ylabel="world x (m), away from the robot")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 1))
    fig.colorbar(sm, ax=ax, label="reachable (pose, grasp face) combinations")
    ax.set_title(f"Reach map: the largest rectangle of cells scoring ≥ {threshold:.0%} is x ∈ [{x0:g}, {x1:g}] m, "
                 f"y ∈ [{y0:g}, {y1:g}] m", fontsize=9)
    fig.legend(loc="outside lower center", ncols=2, fontsize=8)
    with atomic_file(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
