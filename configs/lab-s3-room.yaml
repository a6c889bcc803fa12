# Scenario S3's lab with three robots sharing the room (issue #29, docs/math.md §9): r1 and r2
# swap places along the room's top, r3 crosses under the table. Every daemon of the room runs
# its own copy of this file with its own robot: section; `robotd sim` runs all three together.
robot:
  id: r1
  radius: 0.15
world:
  room: {type: superellipse, center: [0.0, 0.0], a: 2.0, b: 1.5, n: 2}
  obstacles:
    - {type: circle, center: [0.1, -0.1], radius: 0.35}
goal: {x: 1.3, y: 0.7, theta_deg: 0.0}
start: {x: -1.3, y: 0.7, theta_deg: 0.0}
room:
  peers:
    - {id: r2, radius_m: 0.15, start: {x: 1.3, y: 0.7, theta_deg: 180.0}, goal: {x: -1.3, y: 0.7, theta_deg: 180.0}}
    - {id: r3, radius_m: 0.15, start: {x: -1.2, y: -0.9, theta_deg: 0.0}, goal: {x: 1.2, y: -0.9, theta_deg: 0.0}}
  margin_m: 0.05
  priority: id
field:
  kappa: 3.0         # the room adds obstacles: Koditschek–Rimon need a larger κ (docs/math.md §9.2)
  a: 0.5
  lambda: auto
  rho0: auto
controller:
  k1: 0.5
  k2: 5.0
  arrival: {position_m: 0.01, heading_deg: 1.0, margin: 0.5, final_radius_m: 0.03}
limits: {v_max: 0.5, omega_max: 3.0, accel_max: 1.0, alpha_max: 8.0}
sim: {dt: 0.01, duration_s: 60.0}
