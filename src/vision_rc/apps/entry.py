"""The cell's entry endpoint on this machine: one launch per endpoint.

A launch claims its entry endpoint with a lock file (one per endpoint, per user); a second
launch on a taken endpoint is refused, naming the running cell and how to pick another
(``--entry tcp/127.0.0.1:PORT``), or ``--entry auto`` picks a free loopback port.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from vision_rc.config.launch import (
    LaunchFile,
)

__all__ = ["AUTO_ENTRY", "EntryLock", "claim_entry", "entry_lock_path", "free_entry"]


#: what ``--entry`` takes to pick a free loopback port
AUTO_ENTRY = "auto"


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port: int = sock.getsockname()[1]
    return port


def free_entry(host: str = "127.0.0.1") -> str:
    """A loopback entry endpoint on a port nothing listens on now (``--entry auto``)."""
    return f"tcp/{host}:{free_port(host)}"


def entry_lock_path(entry: str) -> Path:
    """The lock file of an entry endpoint: one per endpoint and user, in the temp folder."""
    key = re.sub(r"[^A-Za-z0-9.]+", "_", entry.replace("localhost", "127.0.0.1"))
    return Path(tempfile.gettempdir()) / f"vision-rc-{os.getuid()}" / f"entry-{key}.lock"


@dataclass
class EntryLock:
    """An entry endpoint held by this launch (an exclusive ``flock`` on its lock file,
    released when the process ends, however it ends); ``holder`` says who holds it."""

    path: Path
    fd: int

    def release(self) -> None:
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, 0)
            os.close(self.fd)
            self.fd = -1


def claim_entry(launch: LaunchFile, out: Path) -> EntryLock | str:
    """Hold ``launch``'s entry endpoint for this cell, or why not: the message naming the
    cell that holds it (cell, launch file, pid, run folder) and how to pick another."""
    path = entry_lock_path(launch.entry)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        try:
            holder = json.loads(path.read_text() or "{}")
        except (OSError, json.JSONDecodeError):
            holder = {}
        who = (f"cell {holder.get('cell', '?')!r} (launch file {holder.get('launch_file', '?')}"
               f", launch pid {holder.get('pid', '?')}, run folder {holder.get('out', '?')})")
        return (f"the entry endpoint {launch.entry} is taken by the running {who}: one cell "
                f"per entry endpoint. Stop that cell, or start this one on another endpoint: "
                f"--entry tcp/127.0.0.1:PORT (a free PORT; [cell] entry in the launch file), "
                f"or --entry auto to pick a free one (lock file {path})")
    os.ftruncate(fd, 0)
    os.write(fd, json.dumps({"cell": launch.cell, "launch_file": str(launch.path),
                             "pid": os.getpid(), "out": str(out), "entry": launch.entry,
                             "started": time.strftime("%Y-%m-%d %H:%M:%S")}).encode())
    return EntryLock(path, fd)


