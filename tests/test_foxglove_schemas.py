"""Every message robotd sends under a Foxglove schema name conforms to Foxglove's official definition.

The authority is not robotd: it is the message descriptors that foxglove-sdk ships (the
protobuf FileDescriptorSet of each well-known type, ``foxglove.messages.X.get_schema()``).
Foxglove's JSON encoding of those types requires every field (the official JSON schemas list
all of them as required), encodes time as ``{sec, nsec}``, enums as integers, bytes as base64.
"""

import json
from pathlib import Path

import pytest
import yaml
from foxglove import messages as fm
from google.protobuf import descriptor_pb2
from helpers import free_port, robotd
from mcap.reader import make_reader

from robotd.telemetry import messages, schemas
from robotd.telemetry.recorder import stream_of

ROOT = Path(__file__).resolve().parent.parent
FD = descriptor_pb2.FieldDescriptorProto
NUMBER = (FD.TYPE_DOUBLE, FD.TYPE_FLOAT)
INTEGER = (FD.TYPE_INT32, FD.TYPE_INT64, FD.TYPE_SINT32, FD.TYPE_SINT64, FD.TYPE_SFIXED32, FD.TYPE_SFIXED64)
UNSIGNED = (FD.TYPE_UINT32, FD.TYPE_UINT64, FD.TYPE_FIXED32, FD.TYPE_FIXED64)
TIME_TYPES = (".google.protobuf.Timestamp", ".google.protobuf.Duration")


def official(name: str) -> tuple[dict, dict]:
    """Message and enum descriptors of foxglove.<name> and everything it uses, from foxglove-sdk."""
    short = name.removeprefix("foxglove.")
    fds = descriptor_pb2.FileDescriptorSet.FromString(bytes(getattr(fm, short).get_schema().data))
    msgs, enums = {}, {}
    for f in fds.file:
        for m in f.message_type:
            full = f".{f.package}.{m.name}"
            msgs[full] = m
            for e in m.enum_type:
                enums[f"{full}.{e.name}"] = {v.number for v in e.value}
        for e in f.enum_type:
            enums[f".{f.package}.{e.name}"] = {v.number for v in e.value}
    return msgs, enums


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def problems(msg, type_name: str, msgs: dict, enums: dict, path: str = "") -> list[str]:
    if type_name in TIME_TYPES:
        ok = (isinstance(msg, dict) and set(msg) == {"sec", "nsec"} and all(
            isinstance(msg[k], int) and not isinstance(msg[k], bool) for k in msg) and 0 <= msg["nsec"] < 10**9)
        return [] if ok else [f"{path}: expected a time {{sec, nsec}}, got {msg!r}"]
    d = msgs[type_name]
    if not isinstance(msg, dict):
        return [f"{path}: expected an object ({type_name})"]
    out = [f"{path}.{k}: not a field of {type_name}" for k in sorted(set(msg) - {f.name for f in d.field})]
    for f in d.field:
        p = f"{path}.{f.name}"
        if f.name not in msg:
            out.append(f"{p}: missing (Foxglove's JSON schema requires every field)")
            continue
        v = msg[f.name]
        if f.label == FD.LABEL_REPEATED:
            if not isinstance(v, list):
                out.append(f"{p}: expected an array")
                continue
            for i, x in enumerate(v):
                out += _value(x, f, msgs, enums, f"{p}[{i}]")
        else:
            out += _value(v, f, msgs, enums, p)
    return out


def _value(v, f, msgs: dict, enums: dict, p: str) -> list[str]:
    t = f.type
    if t == FD.TYPE_MESSAGE:
        return problems(v, f.type_name, msgs, enums, p)
    ok = {FD.TYPE_BOOL: isinstance(v, bool), FD.TYPE_STRING: isinstance(v, str), FD.TYPE_BYTES: isinstance(v, str),
          FD.TYPE_ENUM: isinstance(v, int) and not isinstance(v, bool) and v in enums.get(f.type_name, ())}.get(t)
    if ok is None:
        if t in NUMBER:
            ok = _is_num(v)
        elif t in INTEGER:
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif t in UNSIGNED:
            ok = isinstance(v, int) and not isinstance(v, bool) and v >= 0
        else:
            ok = False
    return [] if ok else [f"{p}: {v!r} is not a valid {FD.Type.Name(t)}"]


def conforms(schema_name: str, msg: dict) -> list[str]:
    msgs, enums = official(schema_name)
    return problems(msg, f".{schema_name}", msgs, enums)


# --- the checker itself, and robotd's schema documents ------------------------------------------


def test_checker_rejects_what_the_issue_found():
    """An entity carrying only `lines` (robotd before this fix) is refused; with all arrays it passes."""
    from robotd.config import loader

    cfg = loader.load(ROOT / "configs" / "sim.yaml")
    scene = messages.scene_update(cfg.world, cfg.goal, 1.5)
    assert conforms("foxglove.SceneUpdate", scene) == []
    for prim in messages.PRIMITIVES:
        broken = json.loads(json.dumps(scene))
        del broken["entities"][0][prim]
        assert any(prim in p for p in conforms("foxglove.SceneUpdate", broken)), prim
    bad_time = json.loads(json.dumps(scene))
    bad_time["entities"][0]["timestamp"] = 1.5
    assert conforms("foxglove.SceneUpdate", bad_time)
    pose = messages.pose_in_frame(0.1, 0.2, 0.3, 2.0)
    assert conforms("foxglove.PoseInFrame", pose) == []
    assert conforms("foxglove.PoseInFrame", {**pose, "extra": 1})


def _foxglove_documents(doc: dict, found: dict) -> dict:
    if isinstance(doc, dict):
        if str(doc.get("title", "")).startswith("foxglove.") and doc.get("type") == "object":
            found[doc["title"]] = doc
        for v in doc.values():
            _foxglove_documents(v, found)
    return found


@pytest.mark.parametrize("stream", [s for s, d in schemas.STREAMS.items() if d["title"].startswith("foxglove.")])
def test_stored_schemas_list_and_require_every_official_field(stream):
    """robotd's JSON Schema for a foxglove.* type names exactly the official fields, all required."""
    top = schemas.STREAMS[stream]
    msgs, _ = official(top["title"])
    docs = _foxglove_documents(top, {})
    assert top["title"] in docs
    for title, doc in docs.items():
        d = msgs[f".{title}"]
        fields = [f.name for f in d.field]
        assert sorted(doc["properties"]) == sorted(fields), title
        assert sorted(doc.get("required", [])) == sorted(fields), title


# --- real logs: sim, run, demo ----------------------------------------------------------------------


def _cfg(tmp: Path) -> Path:
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["telemetry"] = {"log_dir": str(tmp / "logs"), "listen": [f"tcp/127.0.0.1:{free_port()}"]}
    p = tmp / "sim.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, str]:
    tmp = tmp_path_factory.mktemp("fox")
    cfg = _cfg(tmp)
    out = {}
    r = robotd("sim", str(ROOT / "configs" / "paper-s1.yaml"), "--out-dir", str(tmp / "sim"), "--no-plot", "--json")
    assert r.returncode == 0, r.stderr
    out["sim"] = json.loads(r.stdout)["log"]
    # arriving is not the point here (a loaded machine may fault a 10x run): the messages are
    r = robotd("run", str(cfg), "--speed", "10", "--json", "-q")
    assert r.returncode in (0, 1), r.stderr
    out["run"] = json.loads(r.stdout)["log"]
    r = robotd("demo", str(cfg), "--out-dir", str(tmp / "demo"), "--json", "-q")
    assert r.returncode in (0, 1), r.stderr
    out["demo"] = json.loads(r.stdout)["log"]
    return out


@pytest.mark.parametrize("kind", ["sim", "run", "demo"])
def test_every_foxglove_message_in_a_log_conforms(logs, kind):
    seen: dict[str, int] = {}
    with open(logs[kind], "rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages():
            # what the log stores as the schema is what robotd publishes and advertises
            assert json.loads(schema.data) == schemas.schema_for(stream_of(channel.topic)), channel.topic
            if not schema.name.startswith("foxglove."):
                continue
            bad = conforms(schema.name, json.loads(msg.data))
            assert bad == [], (channel.topic, bad[:5])
            seen[schema.name] = seen.get(schema.name, 0) + 1
    assert seen.get("foxglove.SceneUpdate", 0) >= 1 and seen.get("foxglove.PoseInFrame", 0) > 100, seen
