"""`wgp view`: the scene, a candidate's grasps and template path, and an executed trajectory in meshcat (`present.viewer`)."""

import time
import webbrowser
from pathlib import Path

import typer


def view(
    data: Path = typer.Option(None, "--data", help="Label dataset (from `wgp label`): the candidate's poses, labels, template path."),
    candidate: int = typer.Option(None, "--candidate", help="candidate_id to show (with --exec alone: default its first trajectory)."),
    exec_dir: Path = typer.Option(None, "--exec", help="`wgp exec-sim` output directory: play the candidate's executed trajectory."),
    ckpt: Path = typer.Option(None, "--ckpt", help="`wgp train` run: colour the grasp pool by model score (default: by label)."),
    html: Path = typer.Option(None, "--html", help="Write one self-contained HTML file (animation included) and exit; no browser needed."),
    screenshot: Path = typer.Option(None, "--screenshot", help="Also render the view in headless Chromium to this PNG and exit."),
    wide: bool = typer.Option(False, "--wide", metavar="", help="Frame the whole workspace (default: the candidate: object, grasps, path)."),
    no_open: bool = typer.Option(False, "--no-open", metavar="", help="Do not open a browser; just print the URL."),
):
    """Show the scene, the Panda, a candidate's grasp pool and template path, and its executed trajectory (meshcat on 127.0.0.1)."""
    import tempfile

    from present.server import LocalMeshcat, ViewerError, check_html_path, screenshot_html
    from present.viewer import draw_view, load_view

    inputs = load_view(data=data, candidate_id=candidate, exec_dir=exec_dir, ckpt=ckpt)  # every input checked before the server starts
    if html is not None:
        check_html_path(html)
    if screenshot is not None:
        check_html_path(screenshot, option="--screenshot", suffixes=(".png",))
    with LocalMeshcat() as server:
        s = draw_view(server.vis, inputs, wide=wide)
        parts = [f"candidate {s['candidate_id']}" if s["candidate_id"] is not None else "scene only"]
        if s["grasps"]:
            scored = f" {s['score_range'][0]:.2f}-{s['score_range'][1]:.2f}" if s["score_range"] else ""
            parts.append(f"{s['grasps']} grasps coloured by {s['colored_by']}{scored}"
                         + (f", top 3: {', '.join(map(str, s['top']))}" if s["top"] else ""))
        if s["fail_sample"] is not None:
            parts.append(f"first failing template sample {s['fail_sample']}")
        if s["frames"]:
            parts.append(f"trajectory of {s['frames']} samples")
        typer.echo("; ".join(parts))
        if screenshot is not None:
            with tempfile.TemporaryDirectory() as tmp:
                page = server.write_html(html if html is not None else Path(tmp) / "view.html")
                typer.echo(f"wrote {screenshot_html(page, screenshot)}" + (f" and {page}" if html is not None else ""))
            return
        if html is not None:
            typer.echo(f"wrote {server.write_html(html)}")
            return
        typer.echo(f"meshcat: {server.web_url}  (Ctrl-C to stop)")
        if not no_open:
            webbrowser.open(server.web_url, new=2)
        try:
            while server.process.poll() is None:
                time.sleep(0.5)
        except KeyboardInterrupt:
            return
        raise ViewerError(f"the meshcat server stopped unexpectedly (exit code {server.process.returncode})")
