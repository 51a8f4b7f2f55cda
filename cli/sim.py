"""`wgp exec-sim`, `wgp compare`: the executed simulation (Newton, OMPL and mujoco are imported by `sims` only when run)."""

import importlib.util
import math
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from cli.progress import LazyProgress


def _check_sim_extra() -> None:
    """Before anything is drawn or written: Newton (the `sim` extra) is installed, else a ModuleNotFoundError that
    `fail_cleanly` words. Found, not imported: importing it takes seconds, and the workers import it when they run."""
    if importlib.util.find_spec("newton") is None:
        raise ModuleNotFoundError("No module named 'newton'", name="newton")


def _progress_bar(console: Console, description: str, unit: str):
    """(Progress, progress(done, total, successes)) drawing one bar from the first call on."""
    bar = LazyProgress(TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[status]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                   console=console)
    task = None

    def progress(done: int, total: int, successes: int) -> None:
        nonlocal task
        status = f"{successes:,} successful {unit}"
        if task is None:
            task = bar.add_task(description, total=total, completed=done, status=status)
        else:
            bar.update(task, completed=done, status=status)

    return bar, progress


def _num(v: float, fmt: str = ".3f") -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def print_exec_summary(s: dict, console: Console) -> None:
    """Totals, failure reasons, timings and the label-agreement table of an exec-sim run."""
    console.print(f"[bold]{s['candidates']:,}[/] candidates: success {s['success_rate']:.1%}, IK gate passed "
                  f"{s['gate_rate']:.1%}, planner solved {_num(s['plan_rate'], '.1%')} of those; "
                  f"mean e_t {_num(1000 * s['e_t_mean'], '.1f')} mm, e_R {_num(math.degrees(s['e_R_mean']), '.2f')}° (successes)")
    console.print("failures: " + ", ".join(f"{k} {v:,}" for k, v in s["failures"].items()))
    if s.get("executed_now"):
        t = s["timings"]
        console.print(f"{s['executed_now']:,} executed now in {s['seconds']:.1f} s, {s['candidates_per_min']:.1f} candidates/min "
                      f"with {s['workers']} worker(s); time (s): gate {t.get('gate', 0):.1f}, planning {t.get('planning', 0):.1f}, "
                      f"physics {t.get('physics', 0):.1f}")
    table = Table(title="agreement of each stored label set with the executed outcomes (accuracy)")
    for col in ("label set", "IK label", "COL label", "IK", "COL", "success", "rows (IK / COL / success)"):
        table.add_column(col, justify="right")
    for r in s["agreement"]:
        table.add_row(r["label_set"], r["ik_label"], r["col_label"], _num(r["ik_accuracy"]), _num(r["col_accuracy"]),
                      _num(r["success_accuracy"]), f"{r['ik_rows']:,} / {r['col_rows']:,} / {r['success_rows']:,}")
    console.print(table)


def exec_sim(
    data: Path = typer.Option(..., "--data", help="Label dataset directory (from `wgp label`)."),
    out: Path = typer.Option(..., "--out", help="Run directory (created; rerun the same command to resume)."),
    n: int = typer.Option(None, "--n", min=1, help="Candidates to execute, stratified over the distance × angle bins "
                          "(default: 10,000, or every available one where fewer)."),
    workers: int = typer.Option(1, min=1, max=256, help="Processes (or Ray actors with --backend ray)."),
    backend: str = typer.Option("local", help="Where the shards run: local (a process pool) or ray (Ray actors)."),
    address: str = typer.Option("auto", help="Ray cluster for --backend ray: auto joins a running one or starts a local one."),
    split: Path = typer.Option(None, "--split", help="A `wgp train` run: sample only its test routes."),
    seed: int = typer.Option(0, help="Seed of the sample and the planner."),
    shard_size: int = typer.Option(20, min=1, help="Candidates per shard (the unit of resume)."),
    config: Path = typer.Option(None, "--config", help="TOML file of exec settings: top-level keys (ExecConfig), \\[sim] (SimConfig), \\[planner] (PlannerConfig)."),
    device: str = typer.Option("cpu", help="Warp device of the gate and the collision checks: cpu or cuda[:N]."),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help="Replace a run with other settings in --out."),
):
    """Execute held-out candidates: IK gate, RRT-Connect transit, Newton physics with a friction grasp."""
    _check_sim_extra()
    from sims.executor import load_exec_config
    from sims.exec_sim import run_exec_sim
    from wgp.parallel import check_backend

    check_backend(backend)
    cfg = load_exec_config(config)
    console = Console()
    bar, progress = _progress_bar(console, "executing", "candidates")
    with bar:
        summary = run_exec_sim(data, out, n=n, workers=workers, seed=seed, split_run=split, shard_size=shard_size,
                               config=cfg, device=device, overwrite=overwrite, progress=progress,
                               backend=backend, address=address)
    print_exec_summary(summary, console)


def compare(
    ckpt: Path = typer.Option(..., "--ckpt", help="Run directory of `wgp train`."),
    out: Path = typer.Option(..., "--out", help="Run directory for compare.json, results/, trials.csv and table1.md / table1.csv."),
    trials: int = typer.Option(100, min=1, help="Trials: distinct pick/place pairs (the paper runs 100)."),
    exec_dir: Path = typer.Option(None, "--exec", help="An exec-sim run of the model's test routes to draw the trials from "
                                  "(the paper's way); default: sample them as exec-sim does."),
    attempts: int = typer.Option(3, min=1, max=16, help="Grasps each method may try per trial (the budget)."),
    workers: int = typer.Option(1, min=1, max=256, help="Processes."),
    data: Path = typer.Option(None, "--data", help="Label dataset (default: the one the model was trained on)."),
    seed: int = typer.Option(0, help="Seed of the trials, the baseline and the planner."),
    rank: str = typer.Option("top", help="The model's attempts: top (the paper's pure top-k) or diverse (ours: the best "
                             "grasp of each surviving face first)."),
    solvable: bool = typer.Option(False, "--solvable", metavar="", help="Ours, not the paper's: only pairs with a candidate feasible "
                                  "by y_ik_gt and y_col_exec."),
    free_spin: int = typer.Option(0, "--free-spin", min=0, max=360, help="Ours: also model_free, which chooses the place's "
                                  "spin (of N evenly spaced on its pedestal and support face) and the grasp jointly."),
    config: Path = typer.Option(None, "--config", help="TOML file of exec settings: top-level keys (ExecConfig), \\[sim] (SimConfig), \\[planner] (PlannerConfig)."),
    device: str = typer.Option("cpu", help="Warp device of the gate and the collision checks."),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help="Replace a comparison with other settings in --out."),
):
    """Rank-then-plan with the model vs the random per-face baseline on identical trials (Table 1)."""
    _check_sim_extra()
    from sims.compare import MEASURES, run_compare
    from sims.executor import load_exec_config

    cfg = load_exec_config(config)
    console = Console()
    bar, progress = _progress_bar(console, "trials", "attempts")
    with bar:
        rows = run_compare(ckpt, out, trials=trials, workers=workers, seed=seed, attempts=attempts, data=data,
                           exec_dir=exec_dir, rank=rank, solvable=solvable, free_spin=free_spin, config=cfg, device=device,
                           overwrite=overwrite, progress=progress)
    heads = [f"succ@{k}" for k in range(1, attempts + 1)] + ["fail"]
    for measure in MEASURES:
        what = ("paper's Succ@K: IK gate + planner success" if measure == "paper"
                else "executed physics success (ours)")
        table = Table(title=f"Table 1, {trials} trials, {what} (95 % interval) — {out / 'table1.md'}")
        for col in ("method", *heads, "calls to 1st", "s to 1st", "collision", "drop", "e_t mm", "e_R °"):
            table.add_column(col, justify="right")
        for r in (r for r in rows if r["measure"] == measure):
            table.add_row(r["method"], *(f"{100 * r[h]:.0f} % ({100 * r[h + '_lo']:.0f}–{100 * r[h + '_hi']:.0f})" for h in heads),
                          _num(r["calls_to_first_success"], ".2f"), _num(r["planning_s_to_first_success"], ".2f"),
                          _num(100 * r["planned_collision_rate"], ".1f"), _num(100 * r["drop_rate"], ".1f"),
                          _num(1000 * r["e_t"], ".1f"), _num(r["e_R_deg"], ".2f"))
            if "paper_fail" in r:
                table.add_row(f"{r['method']} (paper)", *(f"{100 * r['paper_' + h]:.0f} %" for h in heads), "", "", "", "", "",
                              "", style="dim")
        console.print(table)
