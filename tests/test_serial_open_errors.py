"""Hardware-edge failures of the coroware_serial drive, as a user meets them through `robotd run`:
each is one `robotd: error:` line naming the field, the documented exit code, no traceback, and
with --json exactly one JSON object (reason fault, the error's field)."""

from __future__ import annotations

import json
import os
import tty
from pathlib import Path

import pytest
import serial
import yaml
from helpers import ROOT, robotd

from robotd_adapters.coroware_mock import MockFirmware, serving_in_thread


class NakBoard(MockFirmware):
    """Something on a serial line that answers every command NAK: not our board."""

    def _reply(self, cmd: str) -> str:
        return "NAK"


def write_config(tmp_path: Path, **drive) -> Path:
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["drive"] = {"type": "coroware_serial", **drive}
    cfg["telemetry"] = {"enabled": False}
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def check_failure(cfg: Path, field: str, code: int, words: str) -> None:
    r = robotd("run", str(cfg), "-q", timeout=60)
    assert r.returncode == code, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("robotd: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"robotd: error: {field}: "), r.stderr
    assert words in errors[0] and "; " in errors[0], errors[0]  # what is wrong; the fix
    r = robotd("run", str(cfg), "-q", "--json", timeout=60)
    assert r.returncode == code and "Traceback" not in r.stderr, r.stderr
    out = r.stdout.strip().splitlines()
    assert len(out) == 1, r.stdout
    s = json.loads(out[0])
    assert s["reason"] == "fault" and s["error"]["field"] == field and words in s["detail"], s
    assert s["arrived"] is False


def test_missing_port(tmp_path):
    check_failure(write_config(tmp_path, port=str(tmp_path / "ttyUSB9")), "drive.port", 2, "does not exist")


def test_regular_file_is_not_a_serial_port(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("hello")
    check_failure(write_config(tmp_path, port=str(f)), "drive.port", 2, "is not a serial port")


def test_character_device_that_is_not_a_tty():
    # /dev/null opens fine but has no line settings
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        check_failure(write_config(Path(d), port="/dev/null"), "drive.port", 2, "is not a tty")


def test_port_held_by_another_process_is_busy(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    holder = serial.Serial(path, 19200, exclusive=True)  # like a serial console left open
    try:
        check_failure(write_config(tmp_path, port=path), "drive.port", 1, "in use by another process")
    finally:
        holder.close()
        os.close(master)
        os.close(slave)


def test_silent_device_is_a_handshake_timeout(tmp_path):
    fw = MockFirmware(None)
    fw.mute = True
    with serving_in_thread(fw):
        cfg = write_config(tmp_path, port=fw.path, handshake_timeout_s=0.3)
        check_failure(cfg, "drive.port", 1, "no answer")
    assert fw.commands and set(fw.commands) == {"fw"}  # asked who it is, never told to move


def test_device_answering_nak_fails_the_handshake(tmp_path):
    fw = NakBoard(None)
    with serving_in_thread(fw):
        # the NAK fails the handshake at once; the long timeout only keeps a stalled, loaded machine
        # from turning a slow NAK into a handshake timeout
        cfg = write_config(tmp_path, port=fw.path, handshake_timeout_s=10.0)
        check_failure(cfg, "drive.port", 2, "is not a Serializer/Element board")
    assert fw.commands == ["fw", "fw"]  # one handshake per run, nothing after it


@pytest.mark.parametrize("where", ["config", "demo"])
def test_non_standard_baud_is_refused_with_the_rates(tmp_path, where):
    if where == "config":
        r = robotd("run", str(write_config(tmp_path, port="/dev/null", baud=1234)), "-q", timeout=60)
        field = "drive.baud"
    else:
        r = robotd("demo", "--baud", "1234", "-q", "--out-dir", str(tmp_path), timeout=60, cwd=ROOT)
        field = "--baud"
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("robotd: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"robotd: error: {field}: 1234 is not a standard"), r.stderr
    assert "19200" in errors[0] and "115200" in errors[0]


def test_reply_timeout_shorter_than_the_wire_allows_is_refused(tmp_path):
    # at 2400 baud a mogo and its ACK take 104 ms on the wire (25 chars × 10 bits)
    r = robotd("run", str(write_config(tmp_path, port="/dev/null", baud=2400, reply_timeout_s=0.1)), "-q")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().startswith("robotd: error: drive.reply_timeout_s: 0.1 s is shorter"), r.stderr
