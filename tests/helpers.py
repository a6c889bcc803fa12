"""Shared by the tests: the CLI as a user runs it, and a free loopback port."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "robotd.cli"]


def robotd(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run `robotd ARGS…` in a subprocess and capture its output."""
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, **kw)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (the OS picks it)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
