"""A Zenoh lab on loopback for the security and mission tests: a router (`robotd record --mode
router`) with the shipped ACL and credentials, `robotd serve` daemons, client sessions per role.

Every process started here is killed at the end even when an assert fails (``Lab.close`` runs in
a fixture's finally); waiting is on lines the processes print, or on replies, never on sleeps."""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml
from helpers import free_port

from robotd.telemetry.bus import BusSettings, open_session

ROOT = Path(__file__).resolve().parent.parent
ZENOH = ROOT / "configs" / "zenoh"
CLI = [sys.executable, "-m", "robotd.cli"]
CREDENTIALS = {role: ZENOH / f"{role}.json5" for role in ("viewer", "operator", "robot-r1", "robot-r2")}


class Proc:
    """A robotd subprocess whose stderr lines are collected by a thread (readable with a timeout)."""

    def __init__(self, *args: str, cwd: Path | None = None):
        self.args = args
        self.p = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)
        self.lines: queue.Queue[str] = queue.Queue()
        self.err: list[str] = []
        self._out: list[str] = []
        self._pumps = [threading.Thread(target=self._pump, daemon=True),
                       threading.Thread(target=lambda: self._out.extend(self.p.stdout), daemon=True)]
        for t in self._pumps:
            t.start()

    def _pump(self) -> None:
        for line in self.p.stderr:
            self.err.append(line)
            self.lines.put(line)
        self.lines.put("")  # EOF

    @property
    def out(self) -> str:
        return "".join(self._out)

    def wait(self, timeout: float) -> int:
        """Its exit code once it exits by itself (killed if it does not within ``timeout``)."""
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
            raise AssertionError(f"robotd {' '.join(self.args)} did not exit within {timeout:g} s") from None
        for t in self._pumps:
            t.join(10)
        return self.p.returncode

    def wait_line(self, needle: str, timeout: float = 60) -> str:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            if needle in line:
                return line
            if line == "":
                break
        raise AssertionError(f"{needle!r} not printed by robotd {' '.join(self.args)}; stderr:\n{''.join(self.err)}")

    def stop(self, timeout: float = 30) -> int:
        if self.p.poll() is None:
            self.p.terminate()
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
        for t in self._pumps:
            t.join(10)
        return self.p.returncode


class Lab:
    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.procs: list[Proc] = []
        self.sessions: list = []
        self.router_log = tmp / "router.mcap"

    def start(self, *args: str) -> Proc:
        p = Proc(*args)
        self.procs.append(p)
        return p

    def router(self) -> Proc:
        r = self.start("record", "--mode", "router", "--listen", self.endpoint, "--zenoh-config",
                       str(ZENOH / "router-auth.json5"), "--out", str(self.router_log))
        r.wait_line("recording")
        return r

    def daemon_config(self, robot: str, **telemetry) -> Path:
        d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
        d["robot"]["id"] = robot
        d["telemetry"] = {"mode": "client", "connect": [self.endpoint], "record": True,
                          "log_dir": str(self.tmp / robot), **telemetry}
        p = self.tmp / f"{robot}.yaml"
        p.write_text(yaml.safe_dump(d))
        return p

    def serve(self, robot: str, speed: float = 2.0, **telemetry) -> Proc:
        d = self.start("serve", str(self.daemon_config(robot, **telemetry)), "--speed", str(speed))
        d.wait_line("serving")
        return d

    def session(self, role: str | None, mode: str = "client"):  # noqa: ANN201 — a zenoh.Session
        s = open_session(BusSettings(mode=mode, listen=(), connect=(self.endpoint,),
                                     zenoh_config=str(CREDENTIALS[role]) if role else None))
        self.sessions.append(s)
        return s

    def close(self) -> None:
        for s in self.sessions:
            try:
                s.close()
            except Exception:  # noqa: BLE001, S110 — already closed
                pass
        for p in reversed(self.procs):  # daemons first, the router last: logs closed cleanly
            p.stop()


def get(session, key: str, payload: dict | bytes | None = None, timeout: float = 5.0, **kw) -> list:  # noqa: ANN001
    """Every reply to one query, as (ok, decoded body) pairs ([] when nobody answered)."""
    if isinstance(payload, dict):
        payload = json.dumps(payload).encode()
    out = []
    for r in session.get(key, payload=payload, timeout=timeout, **kw):
        body = (r.ok or r.err).payload.to_bytes()
        out.append((r.ok is not None, json.loads(body)))
    return out


def until(pred, timeout: float = 60.0, what: str = "condition"):  # noqa: ANN001, ANN201
    """Re-ask ``pred`` (itself bounded: a Zenoh query with a timeout) until it holds."""
    deadline = time.monotonic() + timeout
    pause = threading.Event()
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        pause.wait(0.05)  # poll interval (a denied query returns at once); the condition decides
    raise AssertionError(f"{what} not reached within {timeout:g} s")


def messages(path: Path) -> list[tuple[str, bytes]]:
    """(topic, payload) of every message in an MCAP file, read with the standard seeking reader."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(ch.topic, m.data) for _, ch, m in make_reader(f).iter_messages()]
