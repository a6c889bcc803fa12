"""Star worlds: φ̃ = φ∘h derivatives on random star worlds, `robotd check`, `robotd field`, S3."""

import json
import math
import random
from pathlib import Path

import yaml
from helpers import coloured_share, png_content, robotd
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd import config
from robotd.control.controller import Controller, ControllerParams
from robotd.control.field import ReferenceField
from robotd.offline.check import run_check
from robotd.offline.sim import simulate
from robotd.offline.worldgen import random_free_pose, random_star_world

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))
VALID_CONFIGS = [p for p in CONFIGS if "as-printed" not in p.name]


def rel(a, b):
    n = math.sqrt(sum(v * v for v in a))
    return math.sqrt(sum((u - v) ** 2 for u, v in zip(a, b))) / max(n, 1e-3)


def fd_best(exact, fd_at):
    """Smallest relative FD error over steps 1e-4…1e-6: the best step depends on the function's scale
    (roundoff grows as the step shrinks, truncation as it grows), not on the derivative under test."""
    return min(rel(exact, fd_at(h)) for h in (1e-4, 1e-5, 1e-6))


@settings(max_examples=60)
@given(st.integers(0, 2**32 - 1))
def test_star_world_derivatives_match_finite_differences(seed):
    rng = random.Random(seed)
    w = random_star_world(rng, rng.randint(1, 3), max_exponent=3)
    goal = random_free_pose(rng, w, 0.15)
    P = w.potential(goal, rng.choice([2.0, 3.0]), 10.0 ** rng.randint(1, 9))
    F = ReferenceField(P, (goal.x, goal.y, rng.uniform(-math.pi, math.pi)), rng.uniform(0.2, 0.8))
    checked = 0
    for _ in range(30):
        p = random_free_pose(rng, w, 0.05)
        x, y = p.x, p.y
        if math.hypot(x - goal.x, y - goal.y) < 0.05 or math.hypot(x - w.room.x, y - w.room.y) < 0.1:
            continue  # the goal (0/0 in the dipole) and the room centre (h not smooth there)
        d = P.derivs(x, y)
        if not (math.isfinite(d[0]) and d[0] < 1.0):
            continue  # this λ sends the point outside the model world: no φ to differentiate
        assert math.isclose(d[0], P.value(x, y), rel_tol=1e-12)
        assert fd_best(d[1:3], lambda h: ((P.value(x + h, y) - P.value(x - h, y)) / (2 * h),
                                          (P.value(x, y + h) - P.value(x, y - h)) / (2 * h))) < 1e-6

        def hess(h):
            a, b, c, e = P.derivs(x + h, y), P.derivs(x - h, y), P.derivs(x, y + h), P.derivs(x, y - h)
            return ((a[1] - b[1]) / (2 * h), (c[1] - e[1]) / (2 * h), (c[2] - e[2]) / (2 * h))

        assert fd_best(d[3:6], hess) < 1e-6
        qx, qy = F.to_goal(x, y)
        if abs(qy) > 0.01:  # F jumps across the goal's positive x-axis by design
            s = F.sample(qx, qy)

            def jac(h):
                fa, fb = F.sample(qx + h, qy).F, F.sample(qx - h, qy).F
                fc, fe = F.sample(qx, qy + h).F, F.sample(qx, qy - h).F
                return ((fa[0] - fb[0]) / (2 * h), (fc[0] - fe[0]) / (2 * h),
                        (fa[1] - fb[1]) / (2 * h), (fc[1] - fe[1]) / (2 * h))

            assert fd_best(s.DF, jac) < 1e-6
        checked += 1
        if checked == 4:
            break



def test_check_passes_every_shipped_config():
    for p in VALID_CONFIGS:
        r = run_check(config.load(p))
        assert r["valid"], (p.name, r["problems"])
        assert r["min_det_dh"] > 0
        mins = [c for c in r["critical_points"] if c["kind"] == "minimum"]
        assert len(mins) == 1 and mins[0]["goal"], p.name
        assert all(c["kind"] == "saddle" for c in r["critical_points"] if not c["goal"])


def test_check_cli_json_on_s3():
    r = robotd("check", str(ROOT / "configs" / "lab-s3.yaml"), "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout)
    assert out["valid"] and out["problems"] == [] and out["min_det_dh"] > 0
    assert {"x", "y", "kind"} <= set(out["critical_points"][0])
    assert math.isclose(out["rho0"], config.load(ROOT / "configs" / "lab-s3.yaml").world.c_room.circumradius())


def write(tmp_path, data):
    p = tmp_path / "w.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_check_finds_a_folding_lambda(tmp_path):
    data = yaml.safe_load((ROOT / "configs" / "lab-s3.yaml").read_text())
    data["field"]["lambda"] = 1.0  # the spec's checked fact: λ = 1 folds near the obstacle
    r = robotd("check", str(write(tmp_path, data)), "--json")
    assert r.returncode == 1
    out = json.loads(r.stdout)
    assert not out["valid"] and out["min_det_dh"] < 0
    assert any("folds" in p for p in out["problems"])
    assert out["suggestions"]["field.lambda"] >= 10


def test_check_finds_a_kappa_too_small_and_suggests_one(tmp_path):
    r = robotd("check", str(ROOT / "tests" / "data" / "cluttered-kappa2.yaml"), "--json")
    assert r.returncode == 1
    out = json.loads(r.stdout)
    assert any("field.kappa = 2 is too small" in p for p in out["problems"])
    k = out["suggestions"]["field.kappa"]
    data = yaml.safe_load((ROOT / "tests" / "data" / "cluttered-kappa2.yaml").read_text())
    data["field"]["kappa"] = k
    fixed = robotd("check", str(write(tmp_path, data)), "--json")
    assert fixed.returncode == 0, fixed.stdout


def test_check_human_output_and_bad_config(tmp_path):
    r = robotd("check", str(ROOT / "configs" / "paper-s1.yaml"))
    assert r.returncode == 0 and "valid" in r.stdout and "saddle" in r.stdout
    r = robotd("check", str(ROOT / "configs" / "paper-s1-as-printed.yaml"))
    assert r.returncode == 2 and "contains the start pose" in r.stderr


def test_superellipse_config_errors(tmp_path):
    data = yaml.safe_load((ROOT / "configs" / "lab-s3.yaml").read_text())
    data["world"]["room"]["n"] = 0
    r = robotd("check", str(write(tmp_path, data)))
    assert r.returncode == 2 and "world.room.n: expected an integer ≥ 1, got 0" in r.stderr
    data["world"]["room"]["n"] = 2
    data["world"]["obstacles"].append({"type": "superellipse", "center": [1.9, 0.0], "a": 0.3, "b": 0.2})
    r = robotd("check", str(write(tmp_path, data)))
    assert r.returncode == 2 and "world.obstacles[1]: is not strictly inside the room" in r.stderr


def test_field_figure_is_written(tmp_path):
    out = tmp_path / "f.png"
    r = robotd("field", str(ROOT / "configs" / "lab-s3.yaml"), "--out", str(out), "--grid", "40")
    assert r.returncode == 0, r.stderr
    px = png_content(out)
    # φ contours in colour, streamlines, outlines: most of the plot area is drawn, in many colours
    # (empty axes have no pixel in colour)
    assert px["drawn"] > 0.1 and px["coloured"] > 0.02 and px["colours"] >= 6, {
        k: px[k] for k in ("drawn", "colours", "coloured")}
    rgb, h, w = px["rgb"], px["height"], px["width"]
    inner = (slice(h // 4, 3 * h // 4), slice(w // 4, 3 * w // 4))  # the room's middle: contours everywhere
    assert coloured_share(rgb, *inner) > 0.02


def test_field_figure_contents():
    import matplotlib.collections as mc

    from robotd.offline import plotting

    cfg = config.load(ROOT / "configs" / "lab-s3.yaml")
    fig = plotting.field_figure(cfg.world, cfg.reference_field(), cfg.goal, 30)
    ax = fig.axes[0]
    assert any(isinstance(c, mc.LineCollection) for c in ax.collections)  # streamlines
    assert len(ax.patches) >= 2  # room and table outlines at least
    assert "reference field" in ax.get_title()


def test_s3_sim_converges_far_inside_the_arrival_tolerance(tmp_path):
    # lab-s3 arrives at 2 cm / 5°; the controller converges well inside that band, not just into it
    data = yaml.safe_load((ROOT / "configs" / "lab-s3.yaml").read_text())
    data["controller"]["arrival"] = {"position_m": 0.004, "heading_deg": 1.0}
    data["sim"]["duration_s"] = 120.0
    r = robotd("sim", str(write(tmp_path, data)), "--json", "--no-plot", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["arrived"] and out["position_error_m"] <= 0.004 and out["heading_error_deg"] <= 1.0
    assert out["min_clearance_m"] > 0


def test_random_star_worlds_never_collide():
    rng = random.Random(20261213)
    outcomes: dict[str, int] = {}
    refused = 0
    min_clear = math.inf
    runs = 60
    for _ in range(runs):
        n = rng.randint(1, 3)
        w = random_star_world(rng, n)
        goal = random_free_pose(rng, w, 0.15)
        start = random_free_pose(rng, w, 0.1)
        kappa = 2.0 + 0.5 * n
        lam = w.choose_lambda(goal, kappa)
        if lam is None:  # `lambda: auto` refuses such a world at load, and `check` says why
            refused += 1
            continue
        f = ReferenceField(w.potential(goal, kappa, lam), (goal.x, goal.y, goal.theta), 0.5)
        res = simulate(w, goal, start, Controller(f, ControllerParams()), 0.01, 40.0)
        outcomes[res.reason] = outcomes.get(res.reason, 0) + 1
        min_clear = min(min_clear, res.min_clearance_m)
    ran = runs - refused
    rate = outcomes.get("arrived", 0) / ran
    print(f"\nrandom star worlds: {runs} generated, {refused} refused (no λ maps them well), {ran} run: "
          f"arrival rate {rate:.1%}, outcomes {outcomes}, min clearance {min_clear:.3f} m")
    assert outcomes.get("fault", 0) == 0 and min_clear > 0
    assert rate >= 0.95
    assert refused <= runs // 3
