"""Failpoints: named places in the service where the fault-injection tests make an error, a crash
or a full disk happen (tests/service/test_faults.py, docs/reliability.md).

Off unless the environment names a folder in `SCAR3D_FAILPOINTS_DIR` (never set in production). A
failpoint fires when that folder holds a file of its name; the file says what happens:

    crash          the process exits at once (os._exit), as if killed
    error          raises FailpointError (an OSError: what a lost object store raises)
    enospc         raises OSError(ENOSPC): the disk is full
    <action> after N   passes N times, then fires

A file is used once (deleted when it fires) unless its text ends with '+'. Files rather than
in-process switches because jobs run in spawned processes; the test writes the file at the moment
it wants the fault.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

ENV = "SCAR3D_FAILPOINTS_DIR"
CRASH_EXIT_CODE = 137
"""The exit code of a process killed with SIGKILL, so a crash looks like one."""


class FailpointError(OSError):
    """The error an `error` failpoint raises."""


def failpoint(name: str) -> None:
    """Fire the failpoint `name` if the test asked for it; a no-op in production."""
    folder = os.environ.get(ENV)
    if not folder:
        return
    path = Path(folder) / name
    try:
        text = path.read_text().strip()
    except (FileNotFoundError, IsADirectoryError):
        return
    sticky = text.endswith("+")
    action, _, count = text.rstrip("+").strip().partition(" after ")
    if count.strip():
        remaining = int(count)
        if remaining > 0:
            path.write_text(f"{action} after {remaining - 1}{'+' if sticky else ''}")
            return
    if not sticky:
        try:
            path.unlink()
        except FileNotFoundError:  # another process fired it first
            return
    if action == "crash":
        os._exit(CRASH_EXIT_CODE)
    if action == "enospc":
        raise OSError(errno.ENOSPC, f"No space left on device (failpoint {name})")
    raise FailpointError(errno.EIO, f"injected failure (failpoint {name})")
