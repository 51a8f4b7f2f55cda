"""`wgp rank`: the best grasps for the user's own pick and place poses, and where to place (`wgp.ranker`)."""

import json
import time
from pathlib import Path

import typer

_POSE_HELP = "'x y z qx qy qz qw' (m, unit quaternion, world frame) or PEDESTAL:FACE:SPIN_DEG, e.g. 16:-X:90"


def rank(
    ckpt: Path = typer.Option(..., "--ckpt", help="`wgp train` run directory."),
    pick: str = typer.Option(None, "--pick", help=f"Pick pose ᵂT_Oi: {_POSE_HELP}."),
    place: list[str] = typer.Option(None, "--place", help="Place pose ᵂT_Of, same forms; repeat for several queries."),
    queries: Path = typer.Option(None, "--queries", help="CSV (columns T_W_Oi, T_W_Of of 7 numbers, as compare's "
                                                         "trials.csv) or JSON list of {T_W_Oi, T_W_Of}: many queries."),
    targets: Path = typer.Option(None, "--targets", help="Choose the placement: rank (target, grasp) pairs jointly over "
                                                         "this file's T_W_Of poses (CSV or JSON, as --queries) for --pick."),
    free_spin: int = typer.Option(0, "--free-spin", min=0, max=360,
                                  help="Choose the placement: rank (spin, grasp) pairs jointly over this many spins of "
                                       "the --place pedestal and support face."),
    k: int = typer.Option(3, "-k", "--k", min=1, help="Grasps (or target, grasp pairs) per query."),
    order: str = typer.Option("top", "--rank", help="top: the k best (the paper's); diverse (ours): the best of each "
                                                    "surviving face first."),
    data: Path = typer.Option(None, "--data", help="The model's label dataset (default: the path in its run.json)."),
    as_json: bool = typer.Option(False, "--json", metavar="", help="Print JSON instead of a table."),
):
    """Rank the grasps of the model's grasp set for your pick and place poses (or choose the placement too)."""
    from wgp.errors import InputError
    from wgp.ranker import Ranker, parse_pose, read_queries, read_targets

    modes = [m for m, on in (("--place", bool(place)), ("--queries", queries is not None), ("--targets", targets is not None),
                             ("--free-spin", free_spin > 0)) if on]
    if modes not in (["--place"], ["--queries"], ["--targets"], ["--place", "--free-spin"]):
        raise InputError("give --pick with --place (one or more), --pick with --targets, --pick with one --place and "
                         f"--free-spin N, or --queries FILE; got {' '.join(modes) or 'none of them'}")
    if (pick is None) == (queries is None):
        raise InputError("--pick is needed with --place and --targets, and not allowed with --queries")
    t0 = time.perf_counter()
    ranker = Ranker(ckpt, data=data)
    loaded = time.perf_counter() - t0
    t1 = time.perf_counter()
    if queries is not None:
        result = ranker.rank(*read_queries(queries), k, rank=order)
    else:
        T_W_Oi = parse_pose(pick, ranker)
        if targets is not None:
            result = ranker.choose(T_W_Oi, read_targets(targets), k)
        elif free_spin:
            if len(place) != 1:
                raise InputError(f"--free-spin takes one --place (its pedestal and support face), got {len(place)}")
            result = ranker.choose(T_W_Oi, ranker.spin_targets(parse_pose(place[0], ranker), free_spin), k)
        else:
            result = ranker.rank(T_W_Oi, [parse_pose(p, ranker) for p in place], k, rank=order)
    ranked = time.perf_counter() - t1
    if as_json:
        typer.echo(json.dumps(result.records(), indent=1))
        return
    _print(result, choosing=targets is not None or free_spin > 0)
    typer.echo(f"{len(result)} quer{'y' if len(result) == 1 else 'ies'} ranked in {ranked * 1000:.1f} ms; "
               f"checkpoint and grasp set loaded in {loaded:.2f} s")


def _print(result, *, choosing: bool) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    for q, rec in enumerate(result.records()):
        first = rec["grasps"][0]
        title = f"query {q}: pick {rec['pedestal_i']}:{rec['support_face_i']}:{rec['spin_i_deg']:.0f}"
        if not choosing:
            title += f" → place {first['pedestal_f']}:{first['support_face_f']}:{first['spin_f_deg']:.0f}"
        table = Table(title=title)
        for col in ("rank", "grasp_id", "face", *(("target", "place") if choosing else ()), "p_ik", "p_col", "score"):
            table.add_column(col, justify="right")
        for g in rec["grasps"]:
            where = (str(g["target"]), f"{g['pedestal_f']}:{g['support_face_f']}:{g['spin_f_deg']:.0f}") if choosing else ()
            table.add_row(str(g["rank"]), str(g["grasp_id"]), g["face"], *where, f"{g['p_ik']:.3f}", f"{g['p_col']:.3f}",
                          f"{g['score']:.3f}")
        console.print(table)
        for w in rec["warnings"]:
            console.print(f"[yellow]outside the training data[/]: {w}")
