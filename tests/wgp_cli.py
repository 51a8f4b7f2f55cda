"""`wgp ARGS` from the tests, two ways: `console_script`, the installed console script in a fresh interpreter (what a
user runs), and `ForkedWgp`, a process forked from a forkserver that imported the CLI's command modules once (the
bad-input corpus of tests/test_bad_input.py: about 100 runs, each then costing its work, not an interpreter start
with the CLI imported, about 1.7 s of CPU).

A `ForkedWgp` case's process sees what a fresh `wgp` would: Warp not yet initialised (the command starts it, as
`wgp` does; checked), file descriptors 1 and 2 on files (so text written below Python is caught too), the
repository root as its folder, and the atexit handlers run at its end. Its children import this module, not the
test file.
"""

import atexit
import multiprocessing
import multiprocessing.connection
import os
import subprocess
import sys
import threading
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
COMMAND_MODULES = ["cli.main", "wgp.train", "wgp.ranker", "wgp.pipeline", "wgp.robot", "wgp.reach", "sims.exec_sim",
                   "sims.compare", "present.viewer", "present.server", "present.report"]
"""What `wgp`'s commands import when they run (cli.main imports them lazily); none of them initialises Warp."""


def console_script(args) -> subprocess.CompletedProcess:
    """`wgp ARGS` through the installed console script, in a fresh interpreter, from the repository root."""
    wgp = Path(sys.executable).with_name("wgp")
    cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([*cmd, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=300, check=False)


def _wgp_main(args: list[str], stdout: str, stderr: str) -> None:
    """A case's process: `wgp ARGS` from the repository root, file descriptors 1 and 2 on the files `stdout`, `stderr`."""
    os.chdir(REPO)
    for fd, path in ((1, stdout), (2, stderr)):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(f, fd)
        os.close(f)
    from warp._src import context

    assert context.runtime is None, "Warp was initialised before the command ran: its start-up text would go unseen"
    from cli.main import app

    try:
        app(args=args, prog_name="wgp")  # exits; multiprocessing makes SystemExit's code the process's exit code
    finally:
        atexit._run_exitfuncs()  # what an interpreter's exit runs (multiprocessing ends its children with os._exit)


class ForkedWgp:
    """`ForkedWgp(logs)(args)` runs `wgp ARGS` (a list of str) as above and returns its subprocess.CompletedProcess;
    `logs` is a folder for the processes' output files. Callable from several threads at once."""

    def __init__(self, logs: Path):
        self.logs = Path(logs)
        self.context = multiprocessing.get_context("forkserver")
        self.context.set_forkserver_preload(COMMAND_MODULES)
        # Process.start() polls every other child, and two threads polling one child both read its exit code off
        # the forkserver's pipe: the second gets EOF, taken as 255. Start and poll under one lock; wait outside it.
        self._lock = threading.Lock()

    def __call__(self, args, timeout: float = 300) -> subprocess.CompletedProcess:
        out, err = (self.logs / f"{uuid.uuid4().hex}.{name}" for name in ("out", "err"))
        p = self.context.Process(target=_wgp_main, args=(list(args), str(out), str(err)))
        with self._lock:
            p.start()
        multiprocessing.connection.wait([p.sentinel], timeout=timeout)
        with self._lock:
            if p.exitcode is None:
                p.kill()
                p.join()
            code = p.exitcode
        return subprocess.CompletedProcess(args, code, out.read_text(), err.read_text())
