"""`wgp report`: an HTML and markdown report of a pipeline run, with plots (`present.report`)."""

from pathlib import Path

import typer


def report(
    run: Path = typer.Option(None, "--run", help="Run root: its data/, main/, exec/, table1/, table2/ subfolders are used where present."),
    data: Path = typer.Option(None, "--data", help="Label dataset (`wgp label`), instead of DIR/data."),
    ckpt: Path = typer.Option(None, "--ckpt", help="Model run (`wgp train`), instead of DIR/main."),
    exec_dir: Path = typer.Option(None, "--exec", help="Exec-sim run (`wgp exec-sim`), instead of DIR/exec."),
    compare: Path = typer.Option(None, "--compare", help="Compare run (`wgp compare`) or its table1.csv, instead of DIR/table1."),
    ablate: Path = typer.Option(None, "--ablate", help="Ablation run (`wgp ablate`) or its table2.csv, instead of DIR/table2."),
    out: Path = typer.Option(None, "--out", help="Output folder (default DIR/report); an older report there is replaced."),
):
    """Write report.html and report.md with PNG plots: label rates per bin, ROC and reliability, Succ@K, e_t / e_R, throughput, Tables 1 and 2."""
    from present.report import build_report

    r = build_report(run, data=data, ckpt=ckpt, exec_dir=exec_dir, compare=compare, ablate=ablate, out=out)
    for line in r["skipped"]:
        typer.echo(f"skipped {line}")
    typer.echo(f"wrote {r['html']} and {r['markdown'].name}: {len(r['figures'])} plots, {r['tables']} tables "
               f"({', '.join(r['sections'])})")
