"""Loopback unless told otherwise; robot ids that are safe as key chunks, file names and users."""

from __future__ import annotations

import ipaddress
import json
import socket

import pytest
import yaml
from helpers import ROOT, robotd

from robotd.config import loader
from robotd.config.schema import ConfigError
from robotd.telemetry import bus

ZENOH = ROOT / "configs" / "zenoh"


def cfg(tmp_path, robot_id="r1", **telemetry):
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["robot"]["id"] = robot_id
    if telemetry:
        d["telemetry"] = telemetry
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def error(path) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        loader.load(path)
    return e.value


def test_empty_listen_is_refused_and_a_client_listens_nowhere(tmp_path):
    e = error(cfg(tmp_path, listen=[]))
    assert e.path == "telemetry.listen" and "every interface" in str(e)
    c = loader.load(cfg(tmp_path, mode="client", connect=["tcp/127.0.0.1:7447"]))
    assert c.telemetry.listen == ()
    conf = bus.zenoh_config(c.telemetry)  # and robotd says so to Zenoh, overriding its defaults
    assert json.loads(conf.get_json("listen/endpoints")) == []
    assert loader.load(cfg(tmp_path)).telemetry.listen == (bus.DEFAULT_ENDPOINT,)


@pytest.mark.parametrize("field,endpoint", [
    ("listen", "tcp/0.0.0.0:7447"), ("listen", "tcp/[::]:7447"), ("listen", "udp/192.168.1.10:7447"),
    ("connect", "tcp/10.0.0.5:7447"), ("connect", "tls/router.lab:7447"), ("connect", "tcp/[2001:db8::1]:7447"),
])
def test_an_endpoint_off_this_machine_needs_allow_network(tmp_path, field, endpoint):
    e = error(cfg(tmp_path, **{field: [endpoint]}))
    assert e.path == f"telemetry.{field}" and "allow_network" in str(e) and endpoint in str(e)


def test_endpoints_hidden_in_the_zenoh_config_file_are_checked_too(tmp_path):
    z = tmp_path / "z.json5"
    z.write_text(json.dumps({"connect": {"endpoints": ["tcp/10.1.2.3:7447"]}}))
    e = error(cfg(tmp_path, mode="client", zenoh_config=str(z)))
    assert e.path == "telemetry.connect" and "tcp/10.1.2.3:7447" in str(e)


def test_on_a_network_the_zenoh_config_must_authenticate(tmp_path):
    net = {"allow_network": True}
    e = error(cfg(tmp_path, mode="client", connect=["tcp/10.0.0.5:7447"], **net))
    assert e.path == "telemetry.connect" and "needs credentials" in str(e)
    e = error(cfg(tmp_path, mode="client", connect=["tcp/10.0.0.5:7447"], zenoh_config=str(ZENOH / "robot-r1.json5"),
                  **net))
    assert e.path == "telemetry.zenoh_config" and "shipped password" in str(e)
    mine = tmp_path / "robot-r1.json5"
    mine.write_text(json.dumps({"transport": {"auth": {"usrpwd": {"user": "robot-r1", "password": "s3cret"}}}}))
    ok = loader.load(cfg(tmp_path, mode="client", connect=["tcp/10.0.0.5:7447"], zenoh_config=str(mine), **net))
    assert ok.telemetry.allow_network and ok.telemetry.connect == ("tcp/10.0.0.5:7447",)
    # listening on the network: a users file *and* an access list
    e = error(cfg(tmp_path, listen=["tcp/0.0.0.0:7447"], zenoh_config=str(mine), **net))
    assert e.path == "telemetry.listen" and "users file" in str(e)
    users = tmp_path / "users.txt"
    users.write_text("robot-r1:s3cret\n")
    noacl = tmp_path / "noacl.json5"
    noacl.write_text(json.dumps({"transport": {"auth": {"usrpwd": {"user": "r", "password": "x",
                                                                   "dictionary_file": str(users)}}}}))
    e = error(cfg(tmp_path, listen=["tcp/0.0.0.0:7447"], zenoh_config=str(noacl), **net))
    assert e.path == "telemetry.listen" and "access-control" in str(e)


def test_a_robot_login_must_match_the_robot_id(tmp_path):
    e = error(cfg(tmp_path, robot_id="r1", mode="client", connect=["tcp/127.0.0.1:7447"],
                  zenoh_config=str(ZENOH / "robot-r2.json5")))
    assert e.path == "telemetry.zenoh_config" and "robot-r2" in str(e) and "robot-r1" in str(e)
    loader.load(cfg(tmp_path, robot_id="r2", mode="client", connect=["tcp/127.0.0.1:7447"],
                    zenoh_config=str(ZENOH / "robot-r2.json5")))


BAD_IDS = ["../../escaped-by-robot-id", "**", "a b$*?#", "a" * 5000, "", "-r1", ".hidden", "r1/x", "r:1", "ü"]


@pytest.mark.parametrize("rid", BAD_IDS, ids=lambda r: repr(r[:20]))
def test_unsafe_robot_ids_are_refused_at_load(tmp_path, rid):
    e = error(cfg(tmp_path, robot_id=rid))
    assert e.path == "robot.id" and len(str(e)) < 300  # one readable line, even for 5,000 characters


def test_the_cli_refuses_them_in_one_line_and_writes_nothing(tmp_path):
    for rid in ("../../escaped-by-robot-id", "**", "a" * 5000):
        r = robotd("run", str(cfg(tmp_path, robot_id=rid, log_dir=str(tmp_path / "logs"))), "--speed", "20",
                   timeout=60)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("robotd: error: robot.id:"), r.stderr
        assert "Traceback" not in r.stderr and not any(tmp_path.parent.glob("escaped*"))
        assert not (tmp_path / "logs").exists()


def test_every_accepted_id_is_a_zenoh_key_chunk_and_a_file_name(tmp_path):
    import zenoh

    for rid in ("r1", "R2", "lab-bot_2", "a" * 64, "0"):
        c = loader.load(cfg(tmp_path, robot_id=rid))
        zenoh.KeyExpr(f"robotd/{c.robot_id}/mission/start")  # Zenoh's own check: raises if not a key
        (tmp_path / f"{c.robot_id}-20260101T000000Z.mcap").write_bytes(b"")  # the OS's own check
    e = error(cfg(tmp_path, robot_id="a" * 65))
    assert e.path == "robot.id"


@pytest.mark.parametrize("endpoint", ["tcp/127.0.0.1:7447", "tcp/127.8.9.10:1", "tcp/[::1]:7447", "tcp/localhost:0",
                                      "unixsock-stream//tmp/z.sock", "tcp/0.0.0.0:7447", "tcp/[::]:0",
                                      "tcp/192.168.0.2:7447", "tcp/example.org:7447", "udp/10.0.0.1:7447"])
def test_is_local_agrees_with_the_standard_library(endpoint):
    host = endpoint.split("/", 1)[1].rsplit(":", 1)[0].strip("[]")
    if endpoint.startswith("unixsock"):
        want = True
    elif host == "localhost":
        want = all(ipaddress.ip_address(a[4][0]).is_loopback for a in socket.getaddrinfo("localhost", 0))
    else:
        try:
            want = ipaddress.ip_address(host).is_loopback
        except ValueError:  # a host name: robotd does not resolve it, so it cannot vouch for it
            want = False
    assert bus.is_local(endpoint) is want
