"""The README's quick pipeline, run as written (label → train → exec-sim → compare → ablate → report → view).

The commands are read from the README's `quick-pipeline` block, so the test follows the README. Only
the sizes change, for the tiny preset (216 candidates): each change below must match its command
exactly once, so a README edit that drops or moves an option fails here instead of passing unseen.
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MARKER = "<!-- quick-pipeline:"
WGP = Path(sys.executable).parent / "wgp"  # the console script that `pip install -e .` puts beside python
TINY_SIZES = {  # README text -> the same on the tiny preset
    "wgp label --out runs/quick/data": "wgp label --out runs/quick/data --preset tiny",
    "--n 200": "--n 8",
    "--trials 100": "--trials 3",
    "--out runs/quick/table2": "--out runs/quick/table2 --epochs 2",
    "wgp view --exec runs/quick/exec --ckpt runs/quick/main": "wgp view --exec runs/quick/exec --ckpt runs/quick/main "
                                                              "--html runs/quick/view.html",
}
SECTIONS = ("Labels", "Model", "Executed simulation", "Table 1", "Table 2")


def readme_pipeline() -> list[str]:
    """The `wgp ...` lines of the README's quick-pipeline code block."""
    text = (REPO / "README.md").read_text()
    assert MARKER in text, "the README lost its quick-pipeline block"
    block = re.search(r"```shell\n(.*?)```", text[text.index(MARKER):], re.S).group(1)
    return [line.strip() for line in block.splitlines() if line.strip().startswith("wgp ")]


def on_tiny(commands: list[str]) -> list[str]:
    """`commands` with TINY_SIZES applied; each replacement must match exactly one command, once."""
    out = list(commands)
    for old, new in TINY_SIZES.items():
        hits = [i for i, c in enumerate(commands) if c.count(old) == 1]
        assert len(hits) == 1, f"{old!r} must appear in exactly one README pipeline command, found {len(hits)}"
        out[hits[0]] = out[hits[0]].replace(old, new)
    return out


def test_the_readme_quick_pipeline_runs_as_written_on_the_tiny_preset(tmp_path):
    commands = readme_pipeline()
    assert [c.split()[1] for c in commands] == ["label", "train", "exec-sim", "compare", "ablate", "report", "view"]
    env = {**os.environ, "COLUMNS": "200"}
    outputs = {}
    for command in on_tiny(commands):
        argv = shlex.split(command)
        r = subprocess.run([str(WGP), *argv[1:]], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, f"{command} exited {r.returncode}:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        outputs[argv[1]] = r.stdout
    run = tmp_path / "runs" / "quick"
    for folder in ("data", "main", "exec", "table1", "table2", "report"):
        assert (run / folder).is_dir(), f"the pipeline did not write runs/quick/{folder}"
    report = outputs["report"]
    assert "skipped" not in report, report
    found = re.search(r"tables \((.*)\)", report).group(1)
    for section in SECTIONS:
        assert section in found, f"wgp report --run found no {section!r} section: {found}"
    html = (run / "report" / "report.html").read_text()
    assert "<img" in html and 'src="data:image/png;base64,' in html  # one file, images inside
    assert (run / "view.html").stat().st_size > 10_000
