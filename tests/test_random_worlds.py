"""Seeded Monte Carlo: random sphere worlds × random starts and goals (spec: almost-global convergence)."""

import math
import random

from robotd.control.controller import Controller, ControllerParams
from robotd.control.field import ReferenceField
from robotd.offline.sim import simulate
from robotd.offline.worldgen import random_free_pose, random_sphere_world

RUNS = 300


GOAL_RADIUS = 0.05  # φ's one true minimum: a stall this close to the goal is a controller failure


def classify(field: ReferenceField, goal, x: float, y: float) -> str:
    """Why a run ended away from the goal: the critical point of φ it stalled at. A stall at the goal
    itself is not excused as a "local minimum": the goal *is* φ's minimum, and arriving there is the job."""
    if math.hypot(x - goal.x, y - goal.y) < GOAL_RADIUS:
        return "at the goal"
    _, gx, gy, hxx, hxy, hyy = field.potential.derivs(x, y)
    tr, det = hxx + hyy, hxx * hyy - hxy * hxy
    if math.hypot(gx, gy) > 0.05:
        return "moving"
    if det < 0:
        return "saddle"
    return "local minimum" if tr > 0 else "local maximum"


def test_random_worlds_never_collide_and_almost_always_arrive():
    rng = random.Random(20261213)
    outcomes: dict[str, int] = {}
    explained: dict[str, int] = {}
    min_clear = math.inf
    for _ in range(RUNS):
        n = rng.randint(1, 4)
        world = random_sphere_world(rng, n)
        goal = random_free_pose(rng, world, 0.1)
        start = random_free_pose(rng, world, 0.08)
        # κ grows with clutter: κ = 2 has spurious minima with 3–4 obstacles, and a large
        # κ flattens φ until the obstacles are felt only micrometres from their surface.
        kappa = 2.0 + 0.5 * n
        field = ReferenceField(world.potential(goal, kappa), (goal.x, goal.y, goal.theta), 0.5)
        res = simulate(world, goal, start, Controller(field, ControllerParams()), 0.01, 40.0)
        outcomes[res.reason] = outcomes.get(res.reason, 0) + 1
        min_clear = min(min_clear, res.min_clearance_m)
        if not res.arrived:
            why = classify(field, goal, res.final.x, res.final.y)
            explained[why] = explained.get(why, 0) + 1
    rate = outcomes.get("arrived", 0) / RUNS
    print(f"\nrandom worlds: {RUNS} runs, arrival rate {rate:.1%}, outcomes {outcomes}, "
          f"non-arrivals stalled at {explained}, min clearance {min_clear:.2e} m")
    assert outcomes.get("fault", 0) == 0 and min_clear > 0
    assert rate >= 0.95
    # every non-arrival is a stall at a critical point of φ away from the goal, not a controller failure
    assert explained.get("moving", 0) == 0 and explained.get("at the goal", 0) == 0
