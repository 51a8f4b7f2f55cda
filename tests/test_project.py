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


def test_help_text_renders_as_written():
    """Every command's --help, rendered by rich at a fixed width: no "<bool>" on flags, no markup eaten into
    empty list items (", ," or ", ."), and every option has its help sentence."""
    import click
    import typer
    from typer.testing import CliRunner

    from cli.main import app

    group = typer.main.get_command(app)
    names = [None, *group.commands]
    for name in names:
        args = [name, "--help"] if name else ["--help"]
        r = CliRunner().invoke(app, args, env={"COLUMNS": "200", "TERM": "dumb"})
        assert r.exit_code == 0, (name, r.output)
        text = " ".join(r.output.split())
        assert "<bool>" not in text and ", ," not in text and ", ." not in text and ": , " not in text, (name, text)
        if name:
            for p in group.commands[name].params:
                if isinstance(p, click.Option):
                    assert p.help, f"wgp {name} {p.opts[0]} has no help text"


LAYERS = ("warp_kernels", "wgp", "sims", "present", "cli")
"""The packages, bottom to top (docs/architecture.md): imports point down only."""


def _absolute_imports(pkg: str):
    """(file, imported name) of every absolute import in package `pkg`; `from a.b import c` gives a.b and a.b.c."""
    for path in sorted((ROOT / pkg).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                yield path.relative_to(ROOT), name


def test_no_package_imports_another_packages_private_module():
    """The packages use each other through public modules only: no `from other._private import`."""
    found = []
    for pkg in LAYERS:
        for path, name in _absolute_imports(pkg):
            top, *rest = name.split(".")
            if top in LAYERS and top != pkg and any(part.startswith("_") for part in rest):
                found.append(f"{path}: {name}")
    assert found == []


def test_imports_point_down():
    """No package imports one above it in LAYERS (wgp and sims know nothing of present or cli)."""
    found = [f"{path}: {name}" for pkg in LAYERS for path, name in _absolute_imports(pkg)
             if name.split(".")[0] in LAYERS[LAYERS.index(pkg) + 1:]]
    assert found == []


def _module_imports() -> dict[str, set[str]]:
    """Module -> the project modules it imports (absolute or relative, at module level or inside functions)."""
    modules = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
               for pkg in LAYERS for p in (ROOT / pkg).rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            found |= {t for t in targets if t in modules and t != name}
        graph[name] = found
    return graph


def test_no_two_modules_import_each_other_directly_or_round_about():
    """The import graph of the project's modules has no cycle (a package's __init__ re-exporting is an edge too)."""
    graph = _module_imports()
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    cycles = []

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(path[path.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_present_loads_meshcat_and_matplotlib_only_when_drawing():
    code = "import sys, json, present.server, present.viewer, present.report; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    loaded = {m.split(".")[0] for m in json.loads(out.stdout.strip().splitlines()[-1])}
    assert not loaded & {"meshcat", "matplotlib", "torch", "newton", "ompl", "mujoco"}, loaded
