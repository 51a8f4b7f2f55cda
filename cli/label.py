"""`wgp label`: generate the grasp–place feasibility label dataset (thin wrapper over `wgp.pipeline.run_label`)."""

import math
from enum import Enum
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
from rich.table import Table
from rich.text import Text

from wgp.dataset import TARGET_COLUMNS
from wgp.pipeline import DEFAULT_LABELLER


class Preset(str, Enum):
    quick = "quick"
    paper = "paper"


class _RateColumn(ProgressColumn):
    """Candidates per second."""

    def render(self, task) -> Text:
        return Text("—" if task.speed is None else f"{task.speed:,.0f} cand/s", style="progress.data.speed")


def _bin_label(k: int, edges, unit: str, scale: float = 1.0) -> str:
    e = [v * scale for v in edges]
    if k == 0:
        return f"< {e[0]:.3g} {unit}" if e else "all"
    if k >= len(e):
        return f"≥ {e[-1]:.3g} {unit}"
    return f"{e[k - 1]:.3g}–{e[k]:.3g} {unit}"


def print_summary(summary, console: Console) -> None:
    """The end-of-run summary: totals, timings and a per-(distance, angle)-bin table of positive rates."""
    console.print(
        f"[bold]{summary.candidates:,}[/] candidates in {summary.shards} shards at {summary.path} "
        f"({summary.shards_skipped} already done); {summary.seconds:.1f} s"
        + (f", {summary.candidates_per_s:,.0f} candidates/s" if summary.candidates_per_s else "")
    )
    if summary.timings:
        console.print("time (s): " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(summary.timings.items())))
    table = Table(title=f"positive rates over known rows (1 = feasible / collision-free); y_col unknown in "
                        f"{summary.unknown_col:.1%} of rows (no IK at G(f))")
    heads = TARGET_COLUMNS
    for col, justify in (("distance", "left"), ("angle change", "left"), ("candidates", "right"), *((h, "right") for h in heads)):
        table.add_column(col, justify=justify)
    for b in summary.bins:
        table.add_row(
            _bin_label(b["dist_bin"], summary.distance_edges, "m"),
            _bin_label(b["ang_bin"], summary.angle_edges, "°", 180.0 / math.pi),
            f"{b['count']:,}",
            *(f"{b['rate_' + h[2:]]:.3f}" for h in heads),
        )
    table.add_row("all", "all", f"{summary.candidates:,}", *(f"{getattr(summary, 'rate_' + h[2:]):.3f}" for h in heads),
                  style="bold")
    console.print(table)


def label(
    out: Path = typer.Option(..., "--out", help="Dataset directory (created; rerun the same command to resume)."),
    device: str = typer.Option("cpu", help="Warp device of the label kernels: cpu or cuda[:N]."),
    config: Path = typer.Option(None, "--config", help="TOML file overriding the preset (see wgp.config)."),
    preset: Preset = typer.Option(Preset.quick, help="quick (~7k candidates, well under 2 min) or paper (~10^6)."),
    seed: int = typer.Option(None, help="Seed of every random choice (overrides the config's)."),
    workers: int = typer.Option(1, min=1, max=256, help="Label processes (or Ray actors with --backend ray)."),
    backend: str = typer.Option("local", help="Where the shards run: local (a process pool) or ray (Ray actors)."),
    address: str = typer.Option("auto", help="Ray cluster for --backend ray: auto joins a running one or starts a local one."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a dataset of a different run in --out."),
    labeller: str = typer.Option(DEFAULT_LABELLER, hidden=True, help="Module providing make_label_context / label_shard."),
):
    """Generate path-aware IK and collision labels for grasp–place candidates into Parquet shards."""
    from wgp.config import load_run_config
    from wgp.pipeline import run_label

    from wgp.shards import check_backend

    check_backend(backend)
    cfg = load_run_config(config, preset=preset.value, seed=seed)
    console = Console()
    with Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _RateColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    ) as bar:
        task = None

        def progress(done: int, total: int) -> None:
            nonlocal task
            if task is None:
                task = bar.add_task("labelling", total=total, completed=done)
            else:
                bar.update(task, completed=done)

        summary = run_label(cfg, out, device=device, workers=workers, overwrite=overwrite, progress=progress,
                            labeller=labeller, preset=preset.value, backend=backend, address=address)
    print_summary(summary, console)
