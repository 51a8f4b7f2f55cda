"""One writer per output folder: every `wgp` command that writes a run folder holds its lock meanwhile.

The lock is an advisory `flock` on the folder itself, so it leaves no file behind and the operating
system drops it when its holder ends, however it ends (a `kill -9` included): a folder whose last
writer was killed is simply taken by the next command. A second writer is refused with one line that
names the holder's pid and command line (read from /proc/locks where there is one).
"""

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .errors import WgpError

__all__ = ["FolderBusyError", "writer_lock"]

_COMMAND_CHARS = 160
"""Longest holder command line quoted in the error."""


class FolderBusyError(WgpError):
    """Another process is writing the folder."""


@contextmanager
def writer_lock(folder) -> Iterator[bool]:
    """Hold the writer lock of `folder` for the block, which gets whether the folder was made for it; raises
    FolderBusyError if another process holds the lock.

    A missing folder (and missing parents) is made first; the ones made are removed again at the end if
    they are still empty, so a command that fails before writing leaves nothing behind.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise WgpError(f"--out {folder} exists and is not a directory")
    made = [p for p in (folder, *folder.parents) if not p.exists()]  # leaf first
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder, os.O_RDONLY)
    except OSError as e:
        raise WgpError(f"--out {folder} cannot be made or opened: {e.strerror}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusyError(f"--out {folder} is being written by {_holder(fd)}; wait for it to end or stop "
                                  "it, or choose another --out") from None
        yield bool(made)
    finally:
        os.close(fd)  # releases the lock
        for p in made:
            try:
                p.rmdir()
            except OSError:
                break


def _holder(fd: int) -> str:
    """'process PID (COMMAND)' of the flock holder of the open folder `fd`, from /proc/locks where readable."""
    st = os.fstat(fd)
    ident = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return "another process"
    for line in lines:
        fields = line.split()  # "1: FLOCK  ADVISORY  WRITE 2729 00:2d:1234 0 EOF"
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == ident:
            pid = fields[4]
            try:
                command = " ".join(Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").replace("\0", " ").split())
            except OSError:
                command = ""
            if len(command) > _COMMAND_CHARS:
                command = command[: _COMMAND_CHARS - 1] + "…"
            return f"process {pid}" + (f" ({command})" if command else "")
    return "another process"
