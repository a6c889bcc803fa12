"""Shared by the tests: the CLI as a user runs it, loopback endpoints, child processes that are
always reaped, a discrete-event clock for the loop, and a look at a PNG's pixels."""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import select
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "robotd.cli"]
# Zenoh binds port 0 itself: a daemon that nobody has to find needs no port picked in advance
ANY_LOOPBACK = "tcp/127.0.0.1:0"

T = TypeVar("T")


def robotd(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run `robotd ARGS…` in a subprocess and capture its output (killed on timeout by subprocess.run)."""
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, **kw)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (the OS picks it). Someone else may take it before
    it is used: callers that must know the port go through :func:`on_free_port`."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PortTaken(Exception):
    """Raised by an ``on_free_port`` starter when the port was taken between pick and bind."""


def on_free_port(start: Callable[[int], T], attempts: int = 5) -> tuple[int, T]:
    """Call ``start(port)`` with a fresh free port until it does not raise :class:`PortTaken`."""
    for _ in range(attempts):
        port = free_port()
        try:
            return port, start(port)
        except PortTaken:
            continue
    raise AssertionError(f"no free loopback port after {attempts} attempts")


class Procs:
    """Child `robotd` processes that are terminated, then killed, whatever the test did."""

    def __init__(self) -> None:
        self.ps: list[subprocess.Popen] = []

    def start(self, *args: str, cwd: str | Path | None = None) -> subprocess.Popen:
        p = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)
        self.ps.append(p)
        return p

    def close(self) -> None:
        for p in self.ps:
            if p.poll() is None:
                p.terminate()
        for p in self.ps:
            try:
                p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
            except ValueError:  # its pipes were already read to the end by the test
                p.wait()


@contextlib.contextmanager
def procs() -> Iterator[Procs]:
    ps = Procs()
    try:
        yield ps
    finally:
        ps.close()


def scan_stderr(proc: subprocess.Popen, needle: str, timeout: float = 30) -> tuple[str | None, list[str]]:
    """(the first stderr line containing ``needle`` or None on EOF / timeout, the lines before it)."""
    deadline = time.monotonic() + timeout
    seen: list[str] = []
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stderr], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = proc.stderr.readline()
        if needle in line:
            return line, seen
        if not line:
            break
        seen.append(line)
    return None, seen


def read_stderr_until(proc: subprocess.Popen, needle: str, timeout: float = 30) -> str:
    """The first stderr line containing ``needle``; AssertionError (with what was seen) on EOF or timeout."""
    line, seen = scan_stderr(proc, needle, timeout)
    if line is None:
        raise AssertionError(f"{needle!r} not seen on stderr; got {''.join(seen[-5:])!r}")
    return line


class VirtualClock:
    """Discrete-event time for the loop and the simulated adapters: ``sleep_until(t)`` returns once
    every other task has had its turn and ``t`` is the earliest pending wake-up. Nothing waits for
    real time, so what a run does is a function of the code alone, never of the machine's load."""

    speed = 1.0

    def __init__(self, t0: float = 0.0, settle: int = 50):
        self._t = t0
        self._sleepers: list[tuple[float, int, asyncio.Future]] = []
        self._n = 0
        self._driver: asyncio.Task | None = None
        self.settle = settle  # scheduler turns given to runnable tasks before time moves on

    def now(self) -> float:
        return self._t

    async def sleep_until(self, t: float) -> None:
        if t <= self._t:
            await asyncio.sleep(0)
            return
        fut = asyncio.get_running_loop().create_future()
        self._n += 1
        heapq.heappush(self._sleepers, (t, self._n, fut))
        if self._driver is None or self._driver.done():
            self._driver = asyncio.ensure_future(self._drive())
        await fut

    async def _drive(self) -> None:
        while self._sleepers:
            for _ in range(self.settle):
                await asyncio.sleep(0)
            t, _, fut = heapq.heappop(self._sleepers)
            if fut.done():  # its task was cancelled
                continue
            self._t = max(self._t, t)
            fut.set_result(None)


def png_content(path: str | Path) -> dict:
    """What a PNG shows, from its decoded pixels: size, the share of pixels that are not the
    background (the most common colour), the share in colour (not white, grey or black: empty axes
    have none), and how many distinct colours each cover ≥ 0.05 % of the image."""
    import matplotlib.image as mpimg
    import numpy as np

    img = mpimg.imread(str(path))
    rgb = np.round(img[..., :3] * 255).astype(np.int32)
    flat = rgb.reshape(-1, 3)
    codes = flat[:, 0] * 65536 + flat[:, 1] * 256 + flat[:, 2]
    values, counts = np.unique(codes, return_counts=True)
    background = values[np.argmax(counts)]
    chroma = flat.max(axis=1) - flat.min(axis=1)
    return {"height": img.shape[0], "width": img.shape[1],
            "drawn": float(np.mean(codes != background)),
            "coloured": float(np.mean(chroma > 60)),
            "colours": int(np.sum(counts >= 0.0005 * codes.size)),
            "rgb": rgb}


def coloured_share(rgb, rows: slice = slice(None), cols: slice = slice(None)) -> float:
    """The share of a region's pixels in colour (see :func:`png_content`)."""
    part = rgb[rows, cols]
    return float(((part.max(axis=-1) - part.min(axis=-1)) > 60).mean())


def mission_time(loop, t: float):  # noqa: ANN001, ANN201 — a ControlLoop; returns a coroutine
    """A coroutine that returns ``t`` s into ``loop``'s mission (on its clock), counted from the
    mission's start, not the clock's: opening the port and the first pose take longer on a loaded
    machine. Call it before the loop runs (it hooks ``loop.mission.start``)."""
    import asyncio

    started = asyncio.Event()
    start = loop.mission.start

    def start_and_tell() -> None:
        start()
        started.set()

    loop.mission.start = start_and_tell

    async def wait() -> None:
        await started.wait()
        await loop.clock.sleep_until(loop.clock.now() + t)
    return wait()
