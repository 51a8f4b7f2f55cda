"""The `wgp` command line: thin typer commands over library functions."""

import contextlib
import functools
import sys

import typer

try:  # typer >= 0.29 vendors click
    from typer._click.exceptions import NoArgsIsHelpError, UsageError
except ImportError:
    from click.exceptions import NoArgsIsHelpError, UsageError

from warp_kernels import InputError as KernelInputError
from warp_kernels import resolve_device
from wgp import init_warp
from wgp.errors import WgpError


class _PlainHelp:
    """--help shows no "<bool>" metavar: help text renders as written."""

    def get_help_option(self, ctx):
        option = super().get_help_option(ctx)
        if option is not None:
            option.metavar = ""
        return option


class _OneLineUsageErrors(_PlainHelp, typer.core.TyperGroup):
    """A usage error (an option value out of range, an unknown option or command) is one line on stderr and exit code 2."""

    def parse_args(self, ctx, args):
        with _one_line_usage_error():
            return super().parse_args(ctx, args)

    def invoke(self, ctx):
        with _one_line_usage_error():
            return super().invoke(ctx)


@contextlib.contextmanager
def _one_line_usage_error():
    try:
        yield
    except NoArgsIsHelpError:
        raise
    except UsageError as e:
        hint = f" (see {e.ctx.command_path} --help)" if e.ctx is not None else ""
        typer.echo(f"error: {' '.join(e.format_message().split())}{hint}", err=True)
        raise typer.Exit(code=2) from None


class _Command(_PlainHelp, typer.core.TyperCommand):
    """A command whose --help shows no "<bool>" metavar, and which refuses an empty option value (`--out ''` would
    otherwise mean the current folder)."""

    def parse_args(self, ctx, args):
        for i, a in enumerate(args):
            name, eq, value = a.partition("=")
            if a.startswith("--") and ((eq and value == "") or (not eq and i + 1 < len(args) and args[i + 1] == "")):
                raise UsageError(f"{name} must not be empty", ctx=ctx)
        return super().parse_args(ctx, args)


app = typer.Typer(cls=_OneLineUsageErrors, add_completion=False, no_args_is_help=True,
                  help="Grasp-dependent placement feasibility labels for a Franka Panda.")


@app.callback()
def _root():
    """Grasp-dependent placement feasibility labels for a Franka Panda."""


_SIM_EXTRA = {"newton", "mujoco", "mujoco_warp", "ompl", "meshcat", "matplotlib", "collada"}
"""Top-level modules of the `sim` extra: a command that needs one says how to install it."""


def fail_cleanly(fn):
    """Turn a WgpError (or a kernel input error, or a missing `sim` extra) into one line on stderr and exit code 2.

    Warp starts quietly first, and a `device` option is checked before the command draws or writes anything.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            init_warp()
            if "device" in kwargs:
                resolve_device(kwargs["device"])
            return fn(*args, **kwargs)
        except (WgpError, KernelInputError) as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(code=2) from None
        except ModuleNotFoundError as e:
            if (e.name or "").split(".")[0] not in _SIM_EXTRA:
                raise
            typer.echo(f"error: this command needs the simulation extra ({e.name} is not installed): "
                       f"pip install -e \".[sim]\"", err=True)
            raise typer.Exit(code=2) from None

    return wrapper


@app.command(cls=_Command)
@fail_cleanly
def robot(
    urdf: str = typer.Option(None, help="URDF file (default: the example-robot-data Panda)."),
    device: str = typer.Option("cpu", help="Warp device for the FK throughput line: cpu or cuda[:N]."),
    batch: int = typer.Option(16384, min=1, help="Configurations in the FK throughput line."),
):
    """Print the kinematic chain, its joint limits and a quick FK throughput line."""
    from rich.console import Console
    from rich.table import Table

    from wgp.robot import describe_robot, load_robot

    info = describe_robot(load_robot(urdf), device=device, batch=batch)
    console = Console()
    table = Table(title=f"{info['name']}: {info['dof']}-DoF chain to {info['tool_link']} (TCP {info['tcp_offset']} m)")
    for col in ("joint", "type", "parent → child", "lower", "upper", "velocity"):
        table.add_column(col)
    for row in info["joints"]:
        table.add_row(*row)
    console.print(table)
    console.print(f"fingers: {', '.join(info['finger_joints'])}; max opening {info['max_opening']:.3f} m; "
                  f"{info['allowed_pairs']} SRDF-allowed self-collision pairs; collision meshes on {info['mesh_links']} links")
    console.print(f"FK throughput on {info['device']}: {info['fk_per_s'] / 1e6:.2f} M configurations/s (batch {batch}, {info['threads']} threads)")


from cli.label import label, reach  # noqa: E402  (after fail_cleanly; cli.label does not import cli.main)

app.command(cls=_Command)(fail_cleanly(label))
app.command(cls=_Command)(fail_cleanly(reach))

from cli.learn import ablate, evaluate, train  # noqa: E402

for _command in (train, evaluate, ablate):
    app.command(cls=_Command)(fail_cleanly(_command))

from cli.sim import compare, exec_sim  # noqa: E402

app.command("exec-sim", cls=_Command)(fail_cleanly(exec_sim))
app.command(cls=_Command)(fail_cleanly(compare))

from cli.rank import rank  # noqa: E402

app.command(cls=_Command)(fail_cleanly(rank))

from cli.view import view  # noqa: E402

app.command(cls=_Command)(fail_cleanly(view))

from cli.report import report  # noqa: E402

app.command(cls=_Command)(fail_cleanly(report))


def main():
    app()


if __name__ == "__main__":
    sys.exit(main())
