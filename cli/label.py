"""`wgp label`: generate the grasp–place feasibility label dataset (thin wrapper over `wgp.pipeline.run_label`)."""

import math
from enum import Enum
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, ProgressColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table
from rich.text import Text

from cli.progress import LazyProgress
from wgp.config import PRESETS
from wgp.dataset import TARGET_COLUMNS
from wgp.pipeline import DEFAULT_LABELLER


Preset = Enum("Preset", {name: name for name in PRESETS}, type=str)
"""The presets of wgp.config.PRESETS, as a typer choice."""


class _RateColumn(ProgressColumn):
    """Candidates labelled per second by this run so far, start-up and compilation included (the summary's figure)."""

    def render(self, task) -> Text:
        done = task.completed - task.fields.get("first", 0)
        rate = done / task.elapsed if task.elapsed and done > 0 else None
        return Text("—" if rate is None else f"{rate:,.0f} cand/s", style="progress.data.speed")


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
        + (f", {summary.candidates_per_s:,.0f} candidates/s end to end (start-up and kernel compilation included)"
           if summary.candidates_per_s else "")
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
    preset: Preset = typer.Option(Preset.quick, help="tiny (216 candidates, for trying things), quick (~7k, well under 2 min) or paper (~10^6)."),
    seed: int = typer.Option(None, help="Seed of every random choice (overrides the config's)."),
    workers: int = typer.Option(1, min=1, max=256, help="Label processes (or Ray actors with --backend ray)."),
    backend: str = typer.Option("local", help="Where the shards run: local (a process pool) or ray (Ray actors)."),
    address: str = typer.Option("auto", help="Ray cluster for --backend ray: auto joins a running one or starts a local one."),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help="Replace a dataset of a different run in --out."),
    labeller: str = typer.Option(DEFAULT_LABELLER, hidden=True, help="Module providing make_label_context / label_shard."),
):
    """Generate path-aware IK and collision labels for grasp–place candidates into Parquet shards."""
    from wgp.config import load_run_config
    from wgp.pipeline import run_label

    from wgp import kernel_cache_is_cold
    from wgp.parallel import check_backend

    check_backend(backend)
    cfg = load_run_config(config, preset=preset.value, seed=seed)
    console = Console()
    compiling = kernel_cache_is_cold()
    if compiling:
        console.print("compiling Warp kernels: the first run on this machine takes about 15 s longer (the kernels "
                      "are cached for later runs)")
    with LazyProgress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _RateColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    ) as bar:
        task = None

        def progress(done: int, total: int) -> None:
            nonlocal task
            if task is None:  # the first shard compiles the kernels on a cold cache: the bar says so meanwhile
                task = bar.add_task("compiling kernels" if compiling else "labelling", total=total, completed=done, first=done)
            else:
                bar.update(task, completed=done, description="labelling")

        summary = run_label(cfg, out, device=device, workers=workers, overwrite=overwrite, progress=progress,
                            labeller=labeller, preset=preset.value, backend=backend, address=address)
    print_summary(summary, console)


def reach(
    workspace_x: tuple[float, float] = typer.Option((0.0, 1.0), "--workspace-x", help="Candidate span in x (m), base on its top edge: X0 X1."),
    workspace_y: tuple[float, float] = typer.Option((-0.8, 0.8), "--workspace-y", help="Candidate span in y (m), symmetric: Y0 Y1."),
    spins: int = typer.Option(8, min=1, max=72, help="Grid spins per side support face."),
    threshold: float = typer.Option(0.5, min=0.0, max=1.0, help="Least fraction of reachable (pose, grasp face) combinations a kept cell needs."),
    preset: Preset = typer.Option(Preset.paper, help="Preset whose cuboid, grasps, template and labeller settings are used."),
    config: Path = typer.Option(None, "--config", help="TOML file overriding the preset (see wgp.config)."),
    plot: Path = typer.Option(None, "--plot", help="Also draw the reach map to this PNG (needs the sim extra's matplotlib)."),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help="Replace an existing --plot file."),
    device: str = typer.Option("cpu", help="Warp device of the pick-side kernels: cpu or cuda[:N]."),
):
    """Score pedestal cells by how many side-support poses the Panda can pick, and print the reachable span (wgp.reach)."""
    import dataclasses

    from wgp.config import load_run_config
    from wgp.errors import ConfigError
    from wgp.reach import reach_map, reachable_span

    if plot is not None:
        if plot.suffix.lower() != ".png":
            raise ConfigError(f"--plot must name a .png file, got {plot}")
        if plot.exists() and not overwrite:
            raise ConfigError(f"{plot} exists; pass --overwrite to replace it")
    cfg = load_run_config(config, preset=preset.value)
    candidate = dataclasses.replace(cfg.scene, workspace_x=workspace_x, workspace_y=workspace_y)
    console = Console()
    with LazyProgress(TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=console) as bar:
        task = None

        def progress(done: int, total: int) -> None:  # the bar appears once the inputs are checked
            nonlocal task
            if task is None:
                task = bar.add_task("pedestal cells", total=total)
            bar.update(task, completed=done)

        rmap = reach_map(candidate, grasps=cfg.grasps, template=cfg.template, labels=cfg.labels, episodes=cfg.episodes,
                         spins=spins, device=device, progress=progress)
    span = reachable_span(rmap, threshold=threshold)
    table = Table(title=f"reach map: supports ±X, ±Y × {spins} spins × 3 grasp faces per cell")
    for col in ("cell", "centre x, y (m)", "from base (m)", "score", "pick templates feasible", "kept"):
        table.add_column(col, justify="right")
    (x0, x1), (y0, y1) = span
    for (i, j), (x, y, _), s, r in zip(rmap.cells.tolist(), rmap.centers, rmap.score, rmap.pick_rate):
        kept = x0 <= x <= x1 and y0 <= y <= y1
        table.add_row(f"({i}, {j})", f"{x:.2f}, {y:+.2f}", f"{math.hypot(x, y):.2f}", f"{s:.2f}", f"{r:.2f}", "yes" if kept else "")
    console.print(table)
    console.print(f"reachable span (every cell ≥ {threshold:g}): workspace_x = [{x0:g}, {x1:g}], workspace_y = [{y0:g}, {y1:g}]", soft_wrap=True)
    preset_span = (tuple(cfg.scene.workspace_x), tuple(cfg.scene.workspace_y))
    same = all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip((*preset_span[0], *preset_span[1]), (x0, x1, y0, y1)))
    console.print(f"the {preset.value} preset's span {preset_span[0]}, {preset_span[1]} " + ("matches it" if same else "differs"), soft_wrap=True)
    if plot is not None:
        from present.report import plot_reach

        plot_reach(rmap, span, plot, threshold=threshold)
        console.print(f"wrote {plot}")
