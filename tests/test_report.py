"""`wgp report` (`present.report`): a full run root gives an HTML and markdown report whose every PNG is a real
image with a caption; Tables 1 and 2 sit next to the paper's numbers; missing or unreadable parts are skipped
with a line, explicit ones are errors; a failed run leaves nothing; an empty run is one line and exit code 2.

The inputs are small and real: the synthetic dataset of `test_train` and a 2-epoch model trained on it, an
exec-sim run written by the exec-sim writers (`RunDir`, `results_table`), Table 1 by `wgp compare`'s own
`table1` / `_write_table1` on hand-made attempts, Table 2 by `wgp ablate`'s writer on hand-made rows."""

import base64
import json
import math
import os
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_train import synthetic_dataset

from present.report import (
    REPORT_HTML,
    REPORT_MD,
    _bin_labels,
    _bin_rates,
    _reliability,
    _roc,
    build_report,
)
from sims.compare import _write_table1, table1
from wgp.runs import EXEC_MANIFEST
from sims.exec_sim import read_exec_results, results_table
from sims.executor import _empty_record
from wgp.runs import RunDir
from wgp.errors import InputError
from wgp.train import PAPER_TABLE2, TrainConfig, _write_table, head_metrics, train_model

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
MIN_PNG_BYTES = 10_000  # a titled, labelled matplotlib plot is tens of kB; an empty canvas is a few
ALL_FIGURES = {"labels_paper.png", "labels_gt.png", "model_ik.png", "model_col.png", "exec_errors.png", "succ_at_k.png"}


def _write_exec(out: Path, data: Path, n: int = 12) -> None:
    """An exec-sim run of n candidates with known outcomes: 4 successes (e_t 5..20 mm), 3 collisions, the rest gated out."""
    records = []
    for k in range(n):
        r = _empty_record(k < 7)
        if k < 7:
            r.update(plan=True, plan_status="Exact solution", planner_calls=1, planning_time=0.5, plan_states=10,
                     plan_waypoints=4, sim_time=12.0, physics_time=3.0, resting=True)
            if k < 4:
                r.update(success=True, failure="none", e_t=0.005 * (k + 1) - 0.001, e_R=math.radians(2.0 * k))
            else:
                r.update(failure="collision", contact_robot_env=True)
        records.append(r)
    ones = np.ones(n, np.int8)
    columns = {"candidate_id": np.arange(n, dtype=np.int64), "pick_id": np.arange(n, dtype=np.int64),
               "route_id": np.zeros(n, np.int16), "dist_bin": np.zeros(n, np.int8), "ang_bin": np.zeros(n, np.int8),
               "y_ik": ones, "y_col": ones, "y_ik_gt": ones, "y_col_gt": ones, "ik_full": np.ones(n, bool),
               "collision_full": np.zeros(n, bool)}
    run = RunDir(out, EXEC_MANIFEST, "wgp-exec-sim", {"shard_rows": [n], "exec_config": {"position_tol": 0.02,
                                                                                      "angle_tol": math.radians(10)}},
                 {"data": str(data)})
    run.prepare(False)
    run.done[0] = run.write_shard(0, results_table(columns, records))
    run.write_manifest()


def _write_table1_run(out: Path) -> None:
    """Four trials, three attempts each: the model solves 3 at attempt 1, the baseline 1 at attempt 2."""
    rows = []
    for t in range(4):
        rows.append(("model", t, 1, t < 3))
        rows += [("model", t, a, False) for a in (2, 3) if t == 3]
        rows += [("baseline", t, 1, False), ("baseline", t, 2, t == 0)] + ([("baseline", t, 3, False)] if t else [])
    res = {"method": np.array([r[0] for r in rows], object), "trial": np.array([r[1] for r in rows]),
           "attempt": np.array([r[2] for r in rows]), "success": np.array([r[3] for r in rows]),
           "planner_calls": np.ones(len(rows), np.int64), "planning_time": np.full(len(rows), 0.4),
           "gate": np.ones(len(rows), bool), "plan": np.ones(len(rows), bool),
           "failure": np.array(["none" if r[3] else "collision" for r in rows], object),
           "e_t": np.where([r[3] for r in rows], 0.008, np.nan), "e_R": np.where([r[3] for r in rows], 0.03, np.nan)}
    out.mkdir(parents=True)
    _write_table1(out, table1(res, trials=4, attempts=3), 3)


def _write_table2_run(out: Path) -> None:
    rows = [{"run": f"{v}-6d", "variant": v, "rotation": "6d", "frames": "abs", "meta": True, "corners": True, "gpose": "pick",
             "dims": 59, "ik": 0.91 + 0.01 * i, "col": 0.88, "ik_auroc": 0.95, "col_auroc": 0.93,
             "paper_ik": PAPER_TABLE2[v]["label"][0], "paper_col": PAPER_TABLE2[v]["label"][1],
             "trajectory_ik": 0.7 if v == "main" else None, "trajectory_col": 0.8 if v == "main" else None,
             "paper_trajectory_ik": PAPER_TABLE2[v]["trajectory"][0], "paper_trajectory_col": PAPER_TABLE2[v]["trajectory"][1],
             "epochs": 2} for i, v in enumerate(("main", "a1"))]
    y = np.array([1, 1, 0, 0])
    lookup = {h: head_metrics(np.array([0.9, 0.6, 0.4, 0.2]), y) for h in ("ik", "col")}
    _write_table(out, rows, TrainConfig(), lookup)
    caption = (out / "table2.md").read_text().splitlines()[0]
    assert "route-disjoint test split" in caption and "IK 1.000, COL 1.000" in caption  # the lookup, beside the model


@pytest.fixture(scope="module")
def run_root(tmp_path_factory):
    """A run root with every standard subfolder."""
    root = tmp_path_factory.mktemp("report_run")
    synthetic_dataset(root / "data", n=3000, unknown_col=0.1)
    train_model(root / "data", root / "main", TrainConfig(max_epochs=2, warmup_epochs=1, batch_size=512))
    _write_exec(root / "exec", root / "data")
    _write_table1_run(root / "table1")
    _write_table2_run(root / "table2")
    return root


class _Page(HTMLParser):
    """The <img> files (`data-file`) and their embedded bytes, and the <figure> blocks (image file and caption)."""

    def __init__(self):
        super().__init__()
        self.images, self.figures, self._fig, self._in_caption, self.embedded = [], [], None, False, {}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            src = a.get("src") or ""
            assert src.startswith("data:image/png;base64,"), f"an image is not embedded: {src[:60]}"
            self.images.append(a.get("data-file"))
            self.embedded[a.get("data-file")] = base64.b64decode(src.split(",", 1)[1])
            if self._fig is not None:
                self._fig["img"] = a.get("data-file")
        elif tag == "figure":
            self._fig = {"img": None, "caption": ""}
        elif tag == "figcaption":
            self._in_caption = True

    def handle_endtag(self, tag):
        if tag == "figure":
            self.figures.append(self._fig)
            self._fig = None
        elif tag == "figcaption":
            self._in_caption = False

    def handle_data(self, data):
        if self._in_caption and self._fig is not None:
            self._fig["caption"] += data


def _page(out: Path) -> _Page:
    p = _Page()
    p.feed((out / REPORT_HTML).read_text(encoding="utf-8"))
    return p


def _check_images(out: Path, page: _Page) -> None:
    pngs = {p.name for p in out.glob("*.png")}
    assert set(page.images) == pngs, (page.images, pngs)
    assert len(page.figures) == len(pngs)
    for fig in page.figures:
        assert fig["img"] in pngs and len(fig["caption"].strip()) > 20, fig
    for name in pngs:
        assert (out / name).stat().st_size > MIN_PNG_BYTES, name
        assert page.embedded[name] == (out / name).read_bytes(), f"report.html embeds another {name}"
        with Image.open(out / name) as im:
            im.verify()
        with Image.open(out / name) as im:
            assert im.format == "PNG" and im.size[0] >= 600 and im.size[1] >= 300, (name, im.size)
            px = np.asarray(im.convert("L"), np.float64)
            assert px.std() > 10, f"{name} looks blank"


def _no_temp_dirs(parent: Path) -> None:
    assert not [p.name for p in parent.iterdir() if p.name.startswith(".")], list(parent.iterdir())


# ---- the pieces -----------------------------------------------------------------------------------

def test_roc_area_and_reliability_match_the_training_metrics():
    rng = np.random.default_rng(0)
    t = rng.random(2000) < 0.3
    p = np.clip(np.round(0.3 * t + rng.random(2000) * 0.7, 2), 0, 1)  # rounded: many ties
    fpr, tpr = _roc(p, t)
    assert fpr[0] == 0 and tpr[0] == 0 and fpr[-1] == pytest.approx(1) and tpr[-1] == pytest.approx(1)
    assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)
    m = head_metrics(p, t.astype(np.int8))
    assert np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2) == pytest.approx(m["auroc"], abs=1e-12)
    mp, freq, count = _reliability(p, t)
    assert count.sum() == len(p) and np.all((mp >= 0) & (mp <= 1))
    assert np.sum(count * np.abs(mp - freq)) / len(p) == pytest.approx(m["ece"], abs=1e-12)


def test_bin_rates_and_labels_of_a_hand_made_grid():
    y = np.array([1, 0, -1, 1, 1, 0], np.int8)
    d = np.array([0, 0, 0, 1, 1, 1])
    a = np.array([0, 0, 0, 0, 0, 1])
    rate, count = _bin_rates(y, d, a, 2, 2)
    assert count.tolist() == [[2, 0], [2, 1]]  # the unknown (-1) row is left out
    assert rate[0, 0] == 0.5 and rate[1, 0] == 1.0 and rate[1, 1] == 0.0 and np.isnan(rate[0, 1])
    assert _bin_labels([0.1, 0.3], 1.0, ".2f") == ["< 0.10", "0.10–0.30", "≥ 0.30"]
    assert _bin_labels([math.pi / 6], 180 / math.pi, ".0f") == ["< 30", "≥ 30"]


# ---- the report -----------------------------------------------------------------------------------

def test_full_run_gives_every_plot_with_a_caption_and_the_papers_tables(run_root, tmp_path):
    out = tmp_path / "rep"
    r = build_report(run_root, out=out)
    assert r["skipped"] == [] and set(r["figures"]) == ALL_FIGURES, r
    assert r["sections"] == ["Labels", "Model", "Executed simulation", "Table 1: model vs baseline", "Table 2: ablations",
                             "Throughput"]
    page = _page(out)
    _check_images(out, page)
    md = (out / REPORT_MD).read_text(encoding="utf-8")
    for name in ALL_FIGURES:
        assert f"]({name})" in md
    assert md.count("![") == len(ALL_FIGURES) and md.count("\n*") >= len(ALL_FIGURES)  # a caption line per plot
    # the curves are of the model's own test split, unknown targets masked: the same AUROC / ECE as run.json
    tm = json.loads((run_root / "main" / "run.json").read_text())["test_metrics"]
    for h in ("ik", "col"):
        cap = next(f["caption"] for f in page.figures if f["img"] == f"model_{h}.png")
        assert f"on the {tm[h]['n']:,} known-target rows" in cap, cap
        assert f"AUROC {tm[h]['auroc']:.4f}, ECE {tm[h]['ece']:.4f}" in cap, (cap, tm[h])
    # Table 1, ours: model 3 of 4 at attempt 1, baseline 1 of 4 at attempt 2, with Wilson intervals (3/4: 30-95 %,
    # 1/4: 5-70 %, 0/4: 0-49 %); the paper's measure: every attempt planned, so all 4 solved at attempt 1 (51-100 %)
    ours = "| executed physics success (ours) |"
    assert f"| model {ours} 75 % (30 %–95 %) | 0 % (0 %–49 %) | 0 % (0 %–49 %) | 25 % (5 %–70 %) |" in md
    assert f"| baseline {ours} 0 % (0 %–49 %) | 25 % (5 %–70 %) | 0 % (0 %–49 %) | 75 % (30 %–95 %) |" in md
    assert "| model | paper's Succ@K (gate + planner) | 100 % (51 %–100 %) | 0 % (0 %–49 %) |" in md
    assert "| model (paper) | paper's Table 1 | 53 % | 30 % | 4 % | 13 % |" in md
    assert "| baseline (paper) | paper's Table 1 | 47 % | 15 % | 12 % | 26 % |" in md
    # Table 2 next to the paper's Table 2; the trajectory set only where it ran
    assert "| main-6d | 0.910 | 0.982 | 0.880 | 0.968 | 0.700 | 0.899 | 0.800 | 0.928 |" in md
    assert "| a1-6d | 0.920 | 0.980 | 0.880 | 0.967 | – | 0.898 | – | 0.929 |" in md
    # the exec-sim outcomes and the throughput figures
    res = read_exec_results(run_root / "exec")
    assert f"| success | {100 * res['success'].mean():.1f} % (4) |" in md and "| failure: collision | 3 |" in md
    assert re.search(r"\| training \| [\d,]+ samples/s", md) and re.search(r"exec-sim, per worker \| [\d.]+ candidates/min", md)
    assert "planning 3.5 s (14%); physics 21.0 s (86%)" in md  # 7 planned candidates: 0.5 s planning, 3 s physics each
    assert "<table>" in (out / REPORT_HTML).read_text() and "0.982" in (out / REPORT_HTML).read_text()
    _no_temp_dirs(tmp_path)


def test_partial_run_skips_what_is_missing_with_a_line(run_root, tmp_path):
    root = tmp_path / "partial"
    root.mkdir()
    (root / "data").symlink_to(run_root / "data")
    (root / "table2").symlink_to(run_root / "table2")
    (root / "table1").mkdir()  # a compare run that has not written table1.csv yet
    (root / "main").mkdir()
    (root / "main" / "run.json").write_text("{")  # a training run cut off before its first checkpoint
    r = build_report(root)
    out = root / "report"
    assert r["out"] == out and r["sections"] == ["Labels", "Table 2: ablations", "Throughput"]
    assert set(r["figures"]) == {"labels_paper.png", "labels_gt.png"}
    skipped = "\n".join(r["skipped"])
    assert "exec/: not in" in skipped and "table1.csv is missing" in skipped, skipped
    assert f"model: {root / 'main'} cannot be read" in skipped, skipped
    page = _page(out)
    _check_images(out, page)
    md = (out / REPORT_MD).read_text(encoding="utf-8")
    assert "Skipped:" in md and "table1.csv is missing" in md and "| main-6d |" in md
    # the same unreadable part named explicitly is an error, and leaves the earlier report as it was
    before = (out / REPORT_HTML).read_bytes()
    with pytest.raises(InputError, match="table1.csv is missing"):
        build_report(root, compare=root / "table1")
    assert (out / REPORT_HTML).read_bytes() == before
    _no_temp_dirs(root)


def test_explicit_inputs_override_and_a_failed_run_leaves_no_report(run_root, tmp_path):
    out = tmp_path / "sub" / "rep"
    r = build_report(compare=run_root / "table1" / "table1.csv", out=out)
    assert r["figures"] == ["succ_at_k.png"] and r["skipped"] == []
    _check_images(out, _page(out))
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    fresh = tmp_path / "fresh" / "rep"
    with pytest.raises(InputError, match="not a `wgp compare` table1"):
        build_report(compare=bad, out=fresh)
    assert not (tmp_path / "fresh").exists()  # nothing left, not even the folder it made
    with pytest.raises(InputError, match="does not exist"):
        build_report(run_root, data=tmp_path / "nowhere")
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("not a report")
    with pytest.raises(InputError, match="not a report directory"):
        build_report(run_root, out=other)
    assert [p.name for p in other.iterdir()] == ["keep.txt"]
    only_bad = tmp_path / "only_bad"
    (only_bad / "table1").mkdir(parents=True)
    with pytest.raises(InputError, match="nothing could be reported: .*table1.csv is missing"):
        build_report(only_bad)
    _no_temp_dirs(only_bad)
    assert [p.name for p in only_bad.iterdir()] == ["table1"]
    with pytest.raises(InputError, match="--out is needed"):
        build_report(ablate=run_root / "table2")


def _cli(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    wgp = Path(sys.executable).with_name("wgp")
    cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
    return subprocess.run([*cmd, "report", *args], check=False, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)


def test_cli_empty_run_is_one_line_and_exit_code_2(tmp_path):
    p = _cli("--run", str(tmp_path))
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: nothing to report") and "Traceback" not in p.stderr, p.stderr
    assert list(tmp_path.iterdir()) == []


def test_cli_writes_the_report_and_prints_what_it_skipped(run_root, tmp_path):
    p = _cli("--run", str(run_root), "--ckpt", str(run_root / "main"), "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    assert "wrote" in p.stdout and "6 plots" in p.stdout and "skipped" not in p.stdout, p.stdout
    assert (tmp_path / "r" / REPORT_HTML).is_file()


def test_labelling_throughput_comes_from_the_shards_label_seconds(tmp_path):
    """3,000 rows labelled in 2 s of recorded shard time: 1,500 labels/s per worker process."""
    data = synthetic_dataset(tmp_path / "data", n=3000)
    manifest = json.loads((data / "manifest.json").read_text())
    manifest["shards"][0]["label_seconds"] = 2.0
    (data / "manifest.json").write_text(json.dumps(manifest))
    r = build_report(data=data, out=tmp_path / "rep")
    assert "1,500 labels/s per worker process (1 shards timed)" in Path(r["markdown"]).read_text()
