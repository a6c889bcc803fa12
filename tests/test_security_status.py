"""`robotd status` skips and counts messages that do not match their stream's schema."""

from __future__ import annotations

import json
import threading

from zenoh_lab import Lab, get, until

GARBAGE = {
    "robotd/x1/status": b"not json",
    "robotd/x1/tick": json.dumps({"t": 0, "k": 0, "state": 5, "commanded": True}).encode(),
    "robotd/x1/pose/filtered": json.dumps({"pose": "nope"}).encode(),
    "robotd/w1/status": json.dumps({"robot": "w1", "state": ["idle"]}).encode(),
}


def test_status_skips_invalid_messages_and_says_which(tmp_path):
    lab = Lab(tmp_path)
    stop = threading.Event()
    try:
        lab.serve("w1", mode="peer", listen=[lab.endpoint], record=False)
        forger = lab.session(None)
        until(lambda: get(forger, "robotd/w1/mission/status", timeout=2.0), what="w1 answering")

        def forge() -> None:  # for as long as the reader listens (it subscribes at a moment we cannot see)
            while not stop.wait(0.05):
                for k, v in GARBAGE.items():
                    forger.put(k, v)

        t = threading.Thread(target=forge, daemon=True)
        t.start()
        p = lab.start("status", "--connect", lab.endpoint, "--wait", "3")
        code = p.wait(60)
        stop.set()
        t.join(10)
        err = "".join(p.err)
        assert code == 0 and "Traceback" not in err, err
        assert p.out.splitlines() == ["w1: idle"]  # the real heartbeat, not the forged one; x1 never validated
        line = next(x for x in p.err if "skipped" in x)
        for k in GARBAGE:
            assert k in line, line
    finally:
        stop.set()
        lab.close()
