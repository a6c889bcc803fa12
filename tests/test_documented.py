"""Every exit code and JSON field the docs promise is produced by some test (issue #28).

The documented codes are read from docs/cli.md (generated from the typer app, so it is what
`--help` says): a command's own "Exit …" sentences, or — where it has none — the reference's
general rule (0 success, 2 bad config or usage); 2 applies to every command. Each (command, code)
is either produced by a named test elsewhere (EXERCISED: the test must exist and mention the
command and the code) or by a row run here (ROWS). A new documented code without either fails.
"""

from __future__ import annotations

import ast
import json
import re
import signal
import subprocess
import threading
from pathlib import Path

import yaml
from helpers import CLI, ROOT, free_port, robotd

CLI_MD = ROOT / "docs" / "cli.md"
CODES = {0, 1, 2, 130, 143}


def sections() -> dict[str, str]:
    """docs/cli.md's text per command (`## robotd mission start` → "mission start")."""
    parts = re.split(r"^## robotd (.+)$", CLI_MD.read_text(), flags=re.M)
    return {parts[i].strip(): parts[i + 1] for i in range(1, len(parts), 2)}


def codes_in(text: str) -> set[int]:
    """The exit codes named in ``text``'s "Exit …" / "exit …" / "exits …" sentences."""
    found: set[int] = set()
    for m in re.finditer(r"\b[Ee]xits?\b(?! codes)([^.|]*)", text):
        found |= {int(n) for n in re.findall(r"(?<![\w.])(\d{1,3})(?![\w.])", m.group(1))} & CODES
    return found


def documented() -> set[tuple[str, int]]:
    out = set()
    secs = sections()
    for cmd, text in secs.items():
        own = codes_in(text)
        if "Exit codes as `robotd run`" in text:
            own |= codes_in(secs["run"])
        out |= {(cmd, c) for c in (own or {0, 2}) | {2}}
    return out


def test_the_reader_finds_what_the_reference_says():
    """The reader itself can fail: known sentences give their codes."""
    assert codes_in("Exit 0 arrived, 1 not arrived, 2 bad config or usage, 130/143 after SIGINT/SIGTERM.") == \
        {0, 1, 2, 130, 143}
    assert codes_in("stops it (exit 0). Prints 10.0 m") == {0}
    d = documented()
    assert {("run", 130), ("run", 143), ("demo", 1), ("mission start", 130), ("configs", 0)} <= d
    assert ("serve", 0) not in d  # serve ends only on a signal (130/143) or a usage error


# (command, code) → the test that produces it. The test must exist and name both.
WALK = "test_newcomer.py::test_every_config_argument_takes_a_shipped_name"  # every CONFIG command → 2
EXERCISED = {
    ("calibrate", 0): "test_calibrate.py::test_mocap_transform_from_two_marked_poses",
    ("calibrate", 1): "test_calibrate.py::test_a_robot_without_room_is_not_driven",
    ("check", 0): "test_newcomer.py::test_check_takes_a_shipped_name",
    ("check", 1): "test_redteam_check_sim.py::test_check_sim_names_colliding_sweep_starts_that_sim_reproduces",
    ("configs", 0): "test_newcomer.py::test_the_first_commands_exit_as_documented",
    ("configs", 2): "test_newcomer.py::test_the_first_commands_exit_as_documented",
    ("demo", 0): "test_coroware.py::test_demo_cli_json_arrives",
    ("field", 0): "test_newcomer.py::test_figures_by_extension_at_200_dpi_by_default",
    ("log recover", 0): "test_logs_recover.py::test_recover_in_place_and_on_a_complete_or_foreign_file",
    ("log recover", 2): "test_logs_recover.py::test_recover_in_place_and_on_a_complete_or_foreign_file",
    ("log layout", 0): "test_foxglove_live.py::test_layout_shows_only_streams_and_fields_robotd_publishes",
    ("mission abort", 0): "test_fleet.py::test_fleet_meets_through_a_router_recorder_and_missions_reach_one_robot",
    ("mission start", 0): "test_newcomer.py::test_serve_console_says_when_a_mission_starts_is_refused_and_ends",
    ("mission start", 1): "test_newcomer.py::test_mission_start_with_nothing_listening_names_robotd_serve",
    ("mission start", 2): "test_redteam_requests.py::test_the_cli_client_refuses_an_out_of_bounds_goal_before_sending",
    ("mission status", 0): "test_fleet.py::test_local_cli_works_unconfigured_on_loopback",
    ("mocap-emit", 2): "test_mocap_emit.py::test_mocap_emit_refuses_what_it_cannot_do",
    ("mock-firmware", 2): "test_serial_mock_robot.py::test_mock_firmware_refuses_bad_options_in_one_line",
    ("plot", 0): "test_logs_missions.py::test_plot_draws_three_missions_with_outcomes",
    ("plot", 2): "test_logs_missions.py::test_empty_log_unknown_robot_and_mission_are_usage_errors",
    ("replay", 0): "test_logs_missions.py::test_each_mission_replays_identical_with_its_own_goal",
    ("replay", 1): "test_telemetry.py::test_replay_of_a_sim_run_is_identical_and_a_changed_gain_is_not",
    ("replay", 2): "test_logs_missions.py::test_empty_log_unknown_robot_and_mission_are_usage_errors",
    ("record", 0): "test_fleet.py::test_local_cli_works_unconfigured_on_loopback",
    ("run", 0): "test_newcomer.py::test_a_mission_runs_through_the_template_adapters",
    ("run", 1): "test_mocap_edge.py::test_no_datagram_at_all_names_the_address_and_the_object",
    ("run", 143): "test_daemon.py::test_sigterm_stops_the_wheels_and_exits_143",
    ("serve", 143): "test_newcomer.py::test_serve_with_sim_serves_and_says_its_missions_are_simulated",
    ("service install", 0): "test_service_unit.py::test_install_writes_refuses_a_different_unit_and_force_overwrites",
    ("service show", 0): "test_service_unit.py::test_show_prints_a_notify_unit_with_watchdog_and_restart",
    ("sim", 0): "test_cli_sim.py::test_sim_json_is_one_object_and_files_are_written",
    ("sim", 1): "test_cli_sim.py::test_not_arrived_exits_1",
    ("status", 0): "test_fleet.py::test_local_cli_works_unconfigured_on_loopback",
    ("sweep", 0): "test_sweep.py::test_sweep_grid_all_arrive_exit_0_and_quiet",
    ("sweep", 1): "test_sweep.py::test_sweep_json_csv_figure_and_rerun_with_sim_start",
    ("vicon-emit", 0): "test_calibrate.py::test_mocap_transform_from_two_marked_poses",
}


def _walk_commands() -> set[str]:
    from test_newcomer import config_commands

    return {" ".join(c) for c in config_commands()}


# Run here, all at once: (command, argv after `robotd` — {slow}, {short}, {port}, {logs} filled in
# per test —, a line to wait for before the signal or None to let it end by itself, the signal,
# the documented code).
ROWS: list[tuple[str, list[str], str | None, int | None, int]] = [
    ("run", ["run", "{slow}"], "t=", signal.SIGINT, 130),
    ("serve", ["serve", "{slow}"], "serving", signal.SIGINT, 130),
    ("demo", ["demo", "{short}", "-q", "--out-dir", "{logs}"], None, None, 1),
    ("demo", ["demo", "--out-dir", "{logs}"], "t=", signal.SIGINT, 130),
    ("demo", ["demo", "--out-dir", "{logs}"], "t=", signal.SIGTERM, 143),
    ("mock-base", ["mock-base", "--router", "--connect", "tcp/127.0.0.1:{port}"], "ready", signal.SIGTERM, 0),
    ("mock-base", ["mock-base", "--connect", "tcp/10.1.2.3:7447"], None, None, 2),
    ("mock-firmware", ["mock-firmware", "-q"], "/dev/pts/", signal.SIGTERM, 0),
    ("mocap-emit", ["mocap-emit", "--to", "127.0.0.1:{port}", "--duration", "0.2"], None, None, 0),
    ("vicon-emit", ["vicon-emit", "--to", "8.8.8.8:51001"], None, None, 2),
    ("log layout", ["log", "layout", "--out", "/proc/robotd-layout.json"], None, None, 2),
    ("record", ["record", "--out", "/proc/robotd.mcap"], None, None, 2),
    ("mission abort", ["mission", "abort", "--robot", "r1", "--connect", "tcp/127.0.0.1:99999"], None, None, 2),
    ("mission status", ["mission", "status", "--robot", "r1", "--connect", "nowhere"], None, None, 2),
    ("status", ["status", "--connect", "nowhere"], None, None, 2),
]
ROW_CASES = {(c, code) for c, _, _, _, code in ROWS} | {("mission start", 130)}  # the last: its own test


def _configs(tmp: Path) -> dict[str, str]:
    sim = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    sim["telemetry"] = {"listen": ["tcp/127.0.0.1:0"], "log_dir": str(tmp / "logs")}
    sim["loop"]["mission_timeout_s"] = 600
    sim["limits"]["v_max"] = 0.01  # a mission that cannot end by itself before the signal
    (tmp / "slow.yaml").write_text(yaml.safe_dump(sim))
    short = yaml.safe_load((ROOT / "configs" / "paper-s1.yaml").read_text())
    short.setdefault("loop", {})["mission_timeout_s"] = 0.5  # far too short to arrive: not arrived
    (tmp / "short.yaml").write_text(yaml.safe_dump(short))
    return {"slow": str(tmp / "slow.yaml"), "short": str(tmp / "short.yaml"), "logs": str(tmp / "demo-logs")}


def _test_source(ref: str) -> str | None:
    file, name = ref.split("::")
    src = (ROOT / "tests" / file).read_text()
    for node in ast.parse(src).body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return ast.get_source_segment(src, node)
    return None


def test_every_documented_exit_code_is_produced_by_a_test():
    walk = _walk_commands()
    missing, stale = [], []
    for cmd, code in sorted(documented()):
        if (cmd, code) in ROW_CASES:
            continue
        if code == 2 and cmd in walk:  # the walk refuses a shipped config every such command must refuse
            continue
        ref = EXERCISED.get((cmd, code))
        if ref is None:
            missing.append(f"{cmd} → {code}")
            continue
        src = _test_source(ref)
        words = cmd.split()
        named = src is not None and all(re.search(rf"(?<![\w-]){re.escape(w)}(?![\w-])", src) for w in words)
        if not named or not re.search(rf"(?<!\d){code}(?!\d)", src):
            stale.append(f"{cmd} → {code}: {ref} does not exist or does not name both")
    assert not missing and not stale, "\n".join(missing + stale)


def test_the_table_names_only_documented_codes():
    """A code the docs no longer promise is taken out of the table (it would test nothing promised)."""
    assert set(EXERCISED) <= documented(), set(EXERCISED) - documented()
    assert ROW_CASES <= documented(), ROW_CASES - documented()


def _wait_for(p: subprocess.Popen, needle: str, seen: list[str], timeout: float) -> bool:
    """True once a line containing ``needle`` came on stderr or stdout (read by threads)."""
    found = threading.Event()

    def pump(stream) -> None:  # noqa: ANN001
        for line in stream:
            seen.append(line)
            if needle in line:
                found.set()

    threads = [threading.Thread(target=pump, args=(s,), daemon=True) for s in (p.stderr, p.stdout)]
    for t in threads:
        t.start()
    ok = found.wait(timeout)
    p._pumps = threads  # noqa: SLF001 — joined by the caller after the process ends
    return ok


def test_the_rows_exit_as_documented(tmp_path):
    """Every row at once (they share nothing: own ports, own folders), then each one's code."""
    names = _configs(tmp_path)
    rows = [(cmd, [a.format(port=free_port(), **names) for a in argv], needle, sig, code)
            for cmd, argv, needle, sig, code in ROWS]
    procs = [subprocess.Popen([*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=tmp_path) for _, argv, _, _, _ in rows]
    results = []
    try:
        for (cmd, argv, needle, sig, code), p in zip(rows, procs, strict=True):
            seen: list[str] = []
            if needle is not None:
                assert _wait_for(p, needle, seen, 120), (cmd, argv, "".join(seen)[-2000:])
                p.send_signal(sig)
                p.wait(60)
                for t in p._pumps:  # noqa: SLF001
                    t.join(10)
                out = "".join(seen)
            else:
                o, e = p.communicate(timeout=120)
                out = o + e
            results.append((cmd, argv, p.returncode, code, out))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    bad = [f"{cmd} {argv}: exit {got}, documented {want}\n{out[-800:]}" for cmd, argv, got, want, out in results
           if got != want or "Traceback" in out]
    assert not bad, "\n".join(bad)


def test_mission_start_wait_exits_130_on_ctrl_c_and_the_mission_goes_on(tmp_path):
    from zenoh_lab import Proc, until

    port = free_port()
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["robot"]["id"] = "w1"
    d["telemetry"] = {"listen": [f"tcp/127.0.0.1:{port}"], "record": False}
    d["loop"]["mission_timeout_s"] = 600
    d["limits"]["v_max"] = 0.01
    cfg = tmp_path / "w1.yaml"
    cfg.write_text(yaml.safe_dump(d))
    ep = f"tcp/127.0.0.1:{port}"
    srv = Proc("serve", str(cfg))
    try:
        srv.wait_line("serving")
        client = Proc("mission", "start", "--robot", "w1", "--goal", "0,0,0", "--connect", ep, "--wait")
        try:
            client.wait_line("t=")  # progress: the mission is running and the client waits on it
            client.p.send_signal(signal.SIGINT)
            assert client.p.wait(30) == 130, "".join(client.err)
        finally:
            client.stop()
        status = until(lambda: (r := robotd("mission", "status", "--robot", "w1", "--connect", ep, timeout=60))
                       .returncode == 0 and r, what="status")
        assert json.loads(status.stdout)["state"] == "running"  # the mission goes on, as documented
    finally:
        srv.stop()


# --- the JSON fields docs/cli.md lists ----------------------------------------------------------------


def json_paragraph() -> str:
    text = CLI_MD.read_text()
    return text[text.index("`robotd sim --json` prints one object"):text.index("| command | what it does |")]


def fields_between(start: str, end: str | None) -> set[str]:
    part = json_paragraph().split(start, 1)[1]
    if end is not None:
        part = part.split(end, 1)[0]
    return set(re.findall(r"`([a-z_0-9]+)`", part))


# a field present only when it applies → the test that sees it (it must name the field)
TRUE_POSE = "test_hwpath_demo.py::test_demo_reports_the_true_pose_and_s1_lands_within_half_a_centimetre_and_a_degree"
SOMETIMES = {
    "detail": "test_daemon.py::test_sigterm_stops_the_wheels_and_exits_143",
    "events": "test_natnet.py::test_unicast_server_away_goes_stale_holds_the_wheels_and_resumes_when_it_is_back",
    "warnings": "test_config_hostile.py::test_run_warns_when_the_world_fails_check",
    "error": "test_newcomer.py::test_a_device_that_fails_to_open_leaves_no_empty_mcap",
    "field": "test_newcomer.py::test_a_device_that_fails_to_open_leaves_no_empty_mcap",
    "drive": "test_newcomer.py::test_a_mission_runs_through_the_template_adapters",
    "true_pose": TRUE_POSE,
    "true_position_error_m": TRUE_POSE,
    "true_heading_error_deg": TRUE_POSE,
    "plant": TRUE_POSE,
    "serial_log": "test_coroware.py::test_demo_cli_json_arrives",
}


def test_every_documented_json_field_is_seen(tmp_path):
    """sim's and the usage error's fields in real output here; run's in test_newcomer's run; the
    ones present only when they apply, and demo's, by the named test (which must name the field)."""
    sim_fields = fields_between("`robotd sim --json` prints one object", "`robotd run --json` prints")
    r = robotd("sim", "sim", "--json", "--out-dir", str(tmp_path), cwd=tmp_path, timeout=120)
    s = json.loads(r.stdout)
    seen = set(s) | set(s["final_pose"])
    kinds = {"arrived", "timeout", "stalled", "aborted", "fault"}  # the values of `reason`, not fields
    assert sim_fields - kinds - set(SOMETIMES) <= seen, sim_fields - kinds - seen
    header = CLI_MD.read_text().split("| command |", 1)[0]
    err_fields = set(re.findall(r'"([a-z_]+)"', header.split('`{"error"', 1)[1].split("}`", 1)[0])) | {"error"}
    bad = robotd("sim", "no-such-config", "--json", cwd=tmp_path)
    e = json.loads(bad.stdout)
    assert bad.returncode == 2 and err_fields <= set(e) | set(e["problems"][0]), err_fields
    demo_fields = fields_between("`robotd demo --json` adds", "The errors are judged")
    for f, ref in SOMETIMES.items():
        src = _test_source(ref)
        assert src is not None and f'"{f}"' in src, f"{f}: {ref} does not exist or does not look at it"
    assert demo_fields <= set(SOMETIMES), demo_fields - set(SOMETIMES)


def test_the_journal_json_fields_docs_service_md_shows_are_written(tmp_path):
    """docs/service.md's `--log-format json` example: every field it shows is in a real run's lines."""
    text = (ROOT / "docs" / "service.md").read_text()
    example = json.loads(text.split("`--log-format json` writes one JSON object per line", 1)[1]
                         .split("```json", 1)[1].split("```", 1)[0])
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["telemetry"] = {"listen": ["tcp/127.0.0.1:0"], "record": False}
    cfg = tmp_path / "j.yaml"
    cfg.write_text(yaml.safe_dump(d))
    r = robotd("run", str(cfg), "--speed", "10", "--log-format", "json", cwd=tmp_path, timeout=120)
    lines = [json.loads(ln) for ln in r.stderr.strip().splitlines()]  # every line one object
    seen = set().union(*lines)
    assert r.returncode in (0, 1) and set(example) <= seen, set(example) - seen
    assert {ln["level"] for ln in lines} <= {"debug", "info", "notice", "warning", "error", "critical"}
