"""`wgp train`, `wgp evaluate`, `wgp ablate`: the feasibility model (torch is imported by wgp.train only when run)."""

import enum
import json
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from cli.progress import LazyProgress


class Variant(str, enum.Enum):
    main = "main"
    a1 = "a1"
    a2 = "a2"
    a3 = "a3"
    a4 = "a4"
    ik_wrist = "ik_wrist"


class Rot(str, enum.Enum):
    sixd = "6d"
    quat = "quat"


class Target(str, enum.Enum):
    paper = "paper"
    gt = "gt"
    exec = "exec"


class SplitKind(str, enum.Enum):
    route = "route"
    pose = "pose"


class StopOn(str, enum.Enum):
    loss = "loss"
    balanced_accuracy = "balanced_accuracy"


_STOP_HELP = ("What early stopping watches on the validation rows: loss (the default) or balanced_accuracy (ours; "
              "better on the pose split, where the loss rises while the accuracy still improves; docs/model.md).")
_TURN_HELP = ("Augmentation (ours; 0 = off): each step turns about half the training rows about the robot base's z axis "
              "by up to this many radians, COL targets masked (IK does not change under the turn); helps on unseen poses.")
_PATIENCE_HELP = "Early stopping: stop after this many epochs without a better validation measure (the paper's 10)."
_SYMMETRY_HELP = ("Augmentation (ours; off by default): each step describes every training row in one of the cuboid's four "
                  "object frames (half turns about its axes), targets kept (the cuboid and gripper are where they were); "
                  "helps on unseen poses, costs a little on the route split (docs/model.md).")
_SPLIT_HELP = ("route: whole routes held out (the paper's); pose: whole object poses held out, so no test row's pick "
               "or place episode is seen in training (rows whose two poses fall in different splits are left out).")


def _bar(console):
    return LazyProgress(TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[status]}"), TimeElapsedColumn(), console=console)


def _updater(bar):
    """progress(name, epoch record) that adds a bar per run on its first epoch (nothing is drawn before)."""
    tasks = {}

    def update(name: str, r: dict) -> None:
        if name not in tasks:
            tasks[name] = bar.add_task(name, total=r["epochs"], status="")
        bar.update(tasks[name], completed=r["epoch"], status=_epoch_status(r))

    return update


def _epoch_status(r: dict) -> str:
    return (f"loss {r['train_loss']:.4f} val {r['val_loss']:.4f} acc IK {r['val_accuracy_ik']:.3f} "
            f"COL {r['val_accuracy_col']:.3f}")


def _metrics_table(title: str, metrics: dict) -> Table:
    table = Table(title=title)
    keys = ("n", "positives", "accuracy", "balanced_accuracy", "auroc", "precision", "recall", "ece")
    table.add_column("head")
    for k in keys:
        table.add_column(k, justify="right")
    for head, m in metrics.items():
        table.add_row(head.upper(), *(f"{m[k]:,}" if isinstance(m[k], int) else f"{m[k]:.4f}" for k in keys))
    return table


def _config(variant, rot, target, seed, epochs, patience, batch_size, threads, split, stop_on, base_turn, cuboid_symmetry,
            trunk: str | None = None):
    from wgp.errors import ConfigError
    from wgp.train import TrainConfig

    widths = {}
    if trunk is not None:
        try:
            widths["trunk"] = tuple(int(w) for w in trunk.split(","))
        except ValueError:
            raise ConfigError(f"--trunk must be comma-separated layer widths such as 256,256,128, got {trunk!r}") from None
    return TrainConfig(variant=variant.value, rotation=rot.value, target=target.value, seed=seed, max_epochs=epochs,
                       patience=patience, batch_size=batch_size, threads=threads, split_kind=split.value,
                       stop_on=stop_on.value, base_turn=base_turn, cuboid_symmetry=cuboid_symmetry, **widths)


def train(
    data: Path = typer.Option(..., "--data", help="Label dataset directory (from `wgp label`)."),
    out: Path = typer.Option(..., "--out", help="Run directory for model.pt and run.json (rerun the same command to resume an interrupted training)."),
    variant: Variant = typer.Option(Variant.main, help="Feature variant: the paper's Table 2 rows, or ik_wrist (ours: main whose IK head is its own MLP on G(f) seen from the base axis at the wrist centre; for unseen poses, docs/model.md)."),
    rot: Rot = typer.Option(Rot.sixd, "--rot", help="Rotation encoding."),
    target: Target = typer.Option(Target.paper, help="Target set: paper (y_ik, y_col), gt (y_ik_gt, y_col_gt) or exec (y_ik_gt, y_col_exec: gt plus the pick-side collisions)."),
    split: SplitKind = typer.Option(SplitKind.route, help=_SPLIT_HELP),
    stop_on: StopOn = typer.Option(StopOn.loss, help=_STOP_HELP),
    base_turn: float = typer.Option(0.0, help=_TURN_HELP),
    cuboid_symmetry: bool = typer.Option(False, "--cuboid-symmetry", metavar="", help=_SYMMETRY_HELP),
    seed: int = typer.Option(0, help="Seed of the split, weights, dropout and batch order."),
    epochs: int = typer.Option(80, min=1, help="Epoch budget (early stopping usually ends sooner)."),
    patience: int = typer.Option(10, min=1, max=1000, help=_PATIENCE_HELP),
    batch_size: int = typer.Option(4096, min=1, help="Rows per step (fewer where an epoch would take under 32 steps)."),
    threads: int = typer.Option(0, min=0, max=1024, help="torch CPU threads (0: torch's default); weights repeat at a fixed count."),
    trunk: str = typer.Option(None, help="Trunk widths, comma-separated (default 128,128,64; a wider one such as 256,256,128 is ours, "
                              "see docs/model.md)."),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help="Replace a trained model (or an interrupted training) in --out."),
):
    """Train the dual-output feasibility MLP on a label dataset (route-disjoint split, early stopping)."""
    from wgp.train import train_model

    cfg = _config(variant, rot, target, seed, epochs, patience, batch_size, threads, split, stop_on, base_turn, cuboid_symmetry, trunk)
    console = Console()
    with _bar(console) as bar:
        update = _updater(bar)
        info = train_model(data, out, cfg, overwrite=overwrite, progress=lambda r: update(f"training {variant.value}-{rot.value}", r))
    r = info["resolved"]
    console.print(f"best epoch {info['best_epoch']} of {len(info['history'])}; split rows {info['split_rows']}; "
                  f"trunk {'-'.join(map(str, cfg.trunk))}, batch {r['batch_size']} ({r['steps_per_epoch']} steps an epoch), "
                  f"{r['threads']} torch threads; run in {out}")
    console.print(_metrics_table(f"test split ({', '.join(info['target_columns'])})", info["test_metrics"]))
    o = info["test_overlap"]
    console.print(f"{split.value} split: test rows whose place / pick episode is also a training row's: "
                  f"{o['place_episodes_seen']:.1%} / {o['pick_episodes_seen']:.1%}; a lookup of the place episode in the "
                  f"training rows scores balanced accuracy IK {info['test_lookup']['ik']['balanced_accuracy']:.4f}, "
                  f"COL {info['test_lookup']['col']['balanced_accuracy']:.4f}; the IK target of the training row whose "
                  f"G(f), seen from the base axis at the wrist centre, is nearest (ours): IK {info['test_nearest_ik']['balanced_accuracy']:.4f}")


def evaluate(
    ckpt: Path = typer.Option(..., "--ckpt", help="Run directory of `wgp train`."),
    data: Path = typer.Option(..., "--data", help="Label dataset directory."),
    split: str = typer.Option("test", help="test, val or train (the run's own split), or all rows."),
    json_out: Path = typer.Option(None, "--json", help="Also write the metrics here as JSON."),
):
    """Per-head metrics of a trained model on a dataset's split: a table, plus JSON."""
    from wgp.errors import InputError
    from wgp.train import evaluate as run_evaluate

    if json_out is not None and (json_out.is_dir() or not json_out.parent.is_dir()):
        raise InputError(f"--json {json_out} must be a file in an existing folder")
    metrics = run_evaluate(ckpt, data, split=split)
    console = Console()
    console.print(_metrics_table(f"{ckpt} on {data} ({split}, {metrics['split_kind']} split)",
                                 {h: metrics[h] for h in ("ik", "col")}))
    if "lookup" in metrics:
        o = metrics["overlap"]
        console.print(f"{split} rows whose place / pick episode is also a training row's: "
                      f"{o['place_episodes_seen']:.1%} / {o['pick_episodes_seen']:.1%}")
        console.print(_metrics_table("lookup baseline: the training rows' positive rate of the same place episode, else "
                                     "(pedestal, support face, grasp face), else overall", metrics["lookup"]))
        console.print(_metrics_table("lookup (ours): the IK target of the training row whose G(f), seen from the base axis at the wrist "
                                     "centre, is nearest", {"ik": metrics["nearest_ik"]}))
    text = json.dumps(metrics, indent=1)
    if json_out is not None:
        json_out.write_text(text + "\n")
    else:
        typer.echo(text)


def ablate(
    data: Path = typer.Option(..., "--data", help="Label dataset directory."),
    out: Path = typer.Option(..., "--out", help="Directory for the runs and table2.md / table2.csv."),
    target: Target = typer.Option(Target.paper, help="Target set."),
    split: SplitKind = typer.Option(SplitKind.route, help=_SPLIT_HELP),
    stop_on: StopOn = typer.Option(StopOn.loss, help=_STOP_HELP),
    base_turn: float = typer.Option(0.0, help=_TURN_HELP),
    cuboid_symmetry: bool = typer.Option(False, "--cuboid-symmetry", metavar="", help=_SYMMETRY_HELP),
    seed: int = typer.Option(0, help="Seed shared by every run (same split)."),
    epochs: int = typer.Option(80, min=1, help="Epoch budget per run."),
    patience: int = typer.Option(10, min=1, max=1000, help=_PATIENCE_HELP),
    batch_size: int = typer.Option(4096, min=1, help="Rows per step (fewer where an epoch would take under 32 steps)."),
    threads: int = typer.Option(0, min=0, max=1024, help="torch CPU threads (0: torch's default); weights repeat at a fixed count."),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help="Retrain every run in --out (without it, a rerun "
                                   "keeps the runs already trained with the same settings)."),
    exec_dir: Path = typer.Option(None, "--exec", help="An exec-sim run of the same dataset: fill the trajectory-set columns "
                                  "(also of an existing ablation, without retraining)."),
):
    """Train the five Table 2 variants and the quaternion main one; write Table 2 (its trajectory set with --exec)."""
    from wgp.train import ablate as run_ablate

    trajectory = None
    if exec_dir is not None:
        from sims.exec_sim import read_exec_results, trajectory_accuracy

        read_exec_results(exec_dir)  # a bad run is an error before any training
        trajectory = lambda run: trajectory_accuracy(run, exec_dir)  # noqa: E731
    cfg = _config(Variant.main, Rot.sixd, target, seed, epochs, patience, batch_size, threads, split, stop_on, base_turn, cuboid_symmetry)
    console = Console()
    with _bar(console) as bar:
        rows = run_ablate(data, out, cfg, overwrite=overwrite, progress=_updater(bar), trajectory=trajectory)
    table = Table(title=f"Table 2 ({target.value} targets) — {out / 'table2.md'}")
    for col in ("run", "dims", "IK", "COL", "paper IK", "paper COL", "traj IK", "traj COL", "paper traj IK", "paper traj COL"):
        table.add_column(col, justify="right")
    for r in rows:
        traj = ("–", "–") if r["trajectory_ik"] is None else (f"{r['trajectory_ik']:.3f}", f"{r['trajectory_col']:.3f}")
        table.add_row(r["run"], str(r["dims"]), f"{r['ik']:.3f}", f"{r['col']:.3f}", f"{r['paper_ik']:.3f}",
                      f"{r['paper_col']:.3f}", *traj, f"{r['paper_trajectory_ik']:.3f}", f"{r['paper_trajectory_col']:.3f}")
    console.print(table)
