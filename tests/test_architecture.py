"""The parts' import directions (docs/architecture.md), read from the source with `ast`.

A part may import only the parts listed for it; the control maths imports no other part at all.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# part → parts it may import (besides itself). Missing parts of robotd are listed so that a new
# folder fails here until someone decides where it sits. The composition (daemon: a config → one
# run, missions over Zenoh, the HIL demos) sits above config, so config may import the runtime's
# parameter classes while nothing below the daemon imports it.
ALLOWED = {
    "control": set(),
    "plant": {"control", "runtime"},
    "config": {"control", "runtime", "telemetry"},
    "runtime": {"control", "config", "telemetry"},
    "telemetry": {"control", "config"},
    "offline": {"control", "config", "runtime", "telemetry", "plant"},
    "adapters": {"config", "runtime", "telemetry", "plant"},
    "daemon": {"control", "config", "runtime", "telemetry", "plant", "adapters"},
    "cli": {"control", "config", "runtime", "telemetry", "offline", "plant", "adapters", "daemon"},
}
# parts below config that may import it only through its typed reader, a leaf (imports no robotd)
SCHEMA_ONLY = {"runtime", "telemetry"}
SCHEMA = "robotd.config.schema"


def part_of_module(name: str) -> str | None:
    parts = name.split(".")
    if parts[0] == "robotd_adapters":
        return "adapters"
    if parts[0] != "robotd" or len(parts) < 2:
        return None
    return parts[1]


def part_of_file(path: Path) -> str:
    rel = path.relative_to(ROOT)
    return "adapters" if rel.parts[0] == "adapters" else rel.parts[1]


def imported_modules(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "robotd":  # `from robotd import config`
                out += [(node.lineno, f"robotd.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, node.module))
    return out


def source_files() -> list[Path]:
    files = [p for p in (ROOT / "robotd").rglob("*.py") if p.parent != ROOT / "robotd"]
    return sorted(files + list((ROOT / "adapters").glob("*.py")))


@pytest.mark.parametrize("path", source_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_parts(path: Path) -> None:
    part = part_of_file(path)
    assert part in ALLOWED, f"{part}: a new part — add it to ALLOWED and docs/architecture.md"
    bad = []
    for line, mod in imported_modules(path):
        other = part_of_module(mod)
        if other is not None and other != part and other not in ALLOWED[part]:
            bad.append(f"line {line}: {mod} ({part} may not import {other})")
        elif other == "config" and part in SCHEMA_ONLY and mod != SCHEMA:
            bad.append(f"line {line}: {mod} ({part} may import config only as {SCHEMA})")
    assert not bad, "\n".join(bad)


def _part_graph(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """The part graph without the arrows into config's leaf reader (it imports nothing back)."""
    return {a: {b for b in bs if not (b == "config" and a in SCHEMA_ONLY)} for a, bs in edges.items()}


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """A cycle in a directed graph (as a path a → … → a), or None."""
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt] if nxt in path else path + [nxt]
            if nxt not in state and (found := visit(nxt, path + [nxt])):
                return found
        state[node] = 2
        return None

    for start in sorted(edges):
        if start not in state and (found := visit(start, [start])):
            return found
    return None


def test_the_parts_import_one_way() -> None:
    """No two parts import each other, directly or round a loop (runtime → telemetry, never back:
    the pose sample lives in telemetry.samples). Checked on ALLOWED and on the imports found."""
    assert _cycle(_part_graph(ALLOWED)) is None, _cycle(_part_graph(ALLOWED))
    found: dict[str, set[str]] = {}
    for path in source_files():
        part = part_of_file(path)
        for _, mod in imported_modules(path):
            other = part_of_module(mod)
            if other is not None and other != part and not (other == "config" and mod == SCHEMA):
                found.setdefault(part, set()).add(other)
    assert _cycle(found) is None, " → ".join(_cycle(found) or [])


def test_cycle_finder_sees_a_cycle() -> None:
    """The cycle check can fail: the old runtime ↔ telemetry arrows are reported."""
    assert _cycle({"runtime": {"telemetry"}, "telemetry": {"runtime"}}) == ["runtime", "telemetry", "runtime"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_control_imports_no_other_part_even_lazily() -> None:
    """The maths is importable and usable with the daemon, adapters, telemetry and CLI absent."""
    for path in sorted((ROOT / "robotd" / "control").glob("*.py")):
        for line, mod in imported_modules(path):
            other = part_of_module(mod)
            assert other in (None, "control"), f"{path.name}:{line} imports {mod}"


def test_checker_sees_a_violation(tmp_path: Path) -> None:
    """The walker itself can fail: a control module importing the loop is reported."""
    f = tmp_path / "bad.py"
    f.write_text("def f():\n    from robotd.runtime.loop import ControlLoop\n    from robotd import cli\n")
    mods = [part_of_module(m) for _, m in imported_modules(f)]
    assert mods == ["runtime", "cli"]


def test_config_schema_is_a_leaf() -> None:
    """The typed reader that runtime and telemetry may import imports no other robotd module."""
    path = ROOT / "robotd" / "config" / "schema.py"
    assert [mod for _, mod in imported_modules(path) if part_of_module(mod)] == []


def test_nothing_below_the_daemon_imports_it() -> None:
    below = [p for p in source_files() if part_of_file(p) not in ("daemon", "cli")]
    bad = [f"{p.relative_to(ROOT)}:{line} {mod}" for p in below for line, mod in imported_modules(p)
           if part_of_module(mod) == "daemon"]
    assert not bad, "\n".join(bad)


def test_top_level_holds_only_parts() -> None:
    entry = {"robotd/__init__.py", "robotd/__main__.py"}
    flat = {str(p.relative_to(ROOT)) for p in (ROOT / "robotd").glob("*.py")} - entry
    assert flat == set()


def test_compat_aliases_are_gone() -> None:
    """robotd.adapters and robotd.schema were removed (CHANGELOG); the real paths remain."""
    import importlib

    for name in ("robotd.adapters", "robotd.schema"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(name)
    from robotd.config.schema import ConfigError, Node  # noqa: F401
    from robotd.runtime.adapters import DRIVE_SINKS, POSE_SOURCES, PoseSource, create  # noqa: F401
