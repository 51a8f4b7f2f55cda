"""The examples check themselves: each runs headless with `--test` (its own assertions) in a subprocess and must
exit 0. Their outputs go to a temporary folder."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = ("label_and_inspect.py", "score_and_view.py", "execute_one.py", "custom_kernel.py", "rank_my_poses.py")


@pytest.mark.parametrize("script", EXAMPLES)
def test_example_passes_its_self_check(script, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)}
    r = subprocess.run([sys.executable, str(REPO / "examples" / script), "--test", "--out", str(tmp_path / "out")],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, f"{script} --test exited {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    assert "test passed" in r.stdout, r.stdout[-3000:]


def test_every_example_has_a_tutorial_docstring_with_its_command():
    import ast

    for script in EXAMPLES:
        doc = ast.get_docstring(ast.parse((REPO / "examples" / script).read_text()))
        assert doc and f"python examples/{script}" in doc and "--test" in doc, script
