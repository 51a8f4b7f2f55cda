"""Project-level contracts: import boundaries, and that CI runs the README's test command."""

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_warp_kernels_imports_only_warp_and_numpy():
    code = "import sys, json, warp_kernels; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    loaded = {m.split(".")[0] for m in json.loads(out.stdout.strip().splitlines()[-1])}
    for forbidden in ("torch", "newton", "trimesh", "wgp", "mujoco", "ompl", "pyarrow", "typer", "rich", "meshcat"):
        assert forbidden not in loaded, f"import warp_kernels loaded {forbidden}"
    third_party = set()
    for path in (ROOT / "warp_kernels").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            third_party |= {n.split(".")[0] for n in names} - set(sys.stdlib_module_names)
    assert third_party <= {"warp", "numpy"}, f"warp_kernels imports {third_party}"


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```(?:bash|sh)\n(.*?)```", text, re.S)
    return [line.strip() for b in blocks for line in b.strip().splitlines() if line.strip() and not line.startswith("#")]


def test_readme_has_two_setup_commands_and_ci_runs_the_test_one():
    commands = _readme_commands()
    assert len(commands) == 2, commands
    test_cmd = next(c for c in commands if "pytest" in c)
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_cmd in ci, f".ci/run must run the README's test command: {test_cmd}"
