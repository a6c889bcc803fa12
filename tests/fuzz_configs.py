"""Config mutations for the fuzzer (tests/test_config_fuzz.py and bench/fuzz_configs.py).

Two kinds, both starting from every shipped config:
- structural: a field anywhere in the YAML tree replaced by a hostile value (huge or tiny numbers,
  NaN, a 400-digit integer, wrong types, long strings, deep lists), deleted, or joined by an
  unknown sibling;
- textual: the YAML text itself damaged (bytes flipped, truncated, an alias bomb, deep nesting,
  tags, a non-UTF-8 byte).
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted([*ROOT.glob("configs/*.yaml"), *ROOT.glob("tests/data/*.yaml")])
BASES = [(p.name, p.read_text(encoding="utf-8")) for p in SHIPPED]
DATA = [yaml.safe_load(t) for _, t in BASES]

HOSTILE = st.one_of(
    st.sampled_from([0, -1, 1, 2, 1e-300, -1e-300, 1e300, -1e300, 1e6, 1e7, 1e9, 1e-9, 2**31 - 1, 2**63, 10**400,
                     float("nan"), float("inf"), float("-inf"), 0.5, 624.0, True, False, None, "", "auto",
                     "127.0.0.1:0", "/dev/null/x", "/dev/zero", "x" * 5000, [], {}, [1, 2], [[[[[]]]]],
                     {"type": "circle"}, "tcp/10.0.0.1:7447", "1e9"]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=30),
    st.lists(st.floats(-10, 10), max_size=3),
)


def paths(tree, prefix=()):
    """Every (path to a value) in a YAML tree, containers included."""
    out = [prefix] if prefix else []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out += paths(v, (*prefix, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            out += paths(v, (*prefix, i))
    return out


def _parent(tree, path):
    for k in path[:-1]:
        tree = tree[k]
    return tree


@st.composite
def structural(draw):
    i = draw(st.integers(0, len(DATA) - 1))
    tree = copy.deepcopy(DATA[i])
    for _ in range(draw(st.integers(1, 3))):
        ps = paths(tree)
        if not ps:
            break
        path = draw(st.sampled_from(ps))
        parent = _parent(tree, path)
        kind = draw(st.sampled_from(["replace", "replace", "replace", "delete", "unknown"]))
        if kind == "replace":
            parent[path[-1]] = copy.deepcopy(draw(HOSTILE))
        elif kind == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            key = draw(st.sampled_from(["typo_field", "wheel_diameter", "radius ", "rate"]))
            parent[key] = copy.deepcopy(draw(HOSTILE))
    try:
        text = yaml.safe_dump(tree, sort_keys=False, allow_unicode=True)
    except (yaml.YAMLError, ValueError, OverflowError):
        text = BASES[i][1]
    return BASES[i][0], text.encode("utf-8", "surrogatepass")


BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcdefgh", "bcdefghi"))


@st.composite
def textual(draw):
    i = draw(st.integers(0, len(BASES) - 1))
    name, text = BASES[i]
    data = bytearray(text.encode("utf-8"))
    kind = draw(st.sampled_from(["flip", "truncate", "insert", "bomb", "deep", "nonutf8", "tag", "dup"]))
    if kind == "flip" and data:
        for _ in range(draw(st.integers(1, 8))):
            j = draw(st.integers(0, len(data) - 1))
            data[j] = draw(st.integers(0, 255))
    elif kind == "truncate":
        data = data[: draw(st.integers(0, len(data)))]
    elif kind == "insert":
        j = draw(st.integers(0, len(data)))
        snippet = draw(st.sampled_from([b"{", b"[", b": ", b"\n  - ", b"&x ", b"*x", b"!!binary ", b"\t", b"---\n",
                                        b"? [a]\n", b"%YAML 1.1\n", b"<<: *x\n", b"!!python/object:os.system\n"]))
        data[j:j] = snippet
    elif kind == "bomb":
        data = bytearray(BOMB.encode() + b"\n" + text.encode())
        if draw(st.booleans()):  # the bomb as a value of a real field
            data = bytearray(text.replace("robot:", "robot:\n  junk: *i\n", 1).encode())
            data[0:0] = BOMB.encode()
    elif kind == "deep":
        n = draw(st.sampled_from([40, 1000, 100_000]))
        data = bytearray(b"robot: " + b"[" * n + b"]" * n + b"\n" + text.encode())
    elif kind == "nonutf8":
        j = draw(st.integers(0, len(data)))
        data[j:j] = draw(st.sampled_from([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x00"]))
    elif kind == "tag":
        data = bytearray(text.replace("goal:", "goal: !!set", 1).encode())
    else:  # a section twice: YAML keeps the last
        data = bytearray((text + "\n" + text.split("\n", 3)[-1]).encode())
    return name, bytes(data)


CONFIGS = st.one_of(structural(), textual())
