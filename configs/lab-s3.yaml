# Scenario S3 of Valbuena & Tanner (Figs. 8–9): the lab experiment.
#
# The paper gives neither the room's size nor the table's radius. Picked here, and
# plausible for the photographs: a 4 m × 3 m taped area modelled as a superellipse
# with n = 2 (a rounded rectangle), centred on the mocap origin, and a round table of
# radius 0.35 m that contains the world origin (as the paper says), centred at
# (0.1, −0.1). The CoroBot is ~0.3 m across: robot radius 0.15 m. Goal and start are
# the paper's numbers.
robot:
  id: corobot
  radius: 0.15
world:
  room: {type: superellipse, center: [0.0, 0.0], a: 2.0, b: 1.5, n: 2}
  obstacles:
    - {type: circle, center: [0.1, -0.1], radius: 0.35}
goal: {x: 0.5, y: 0.5, theta_deg: -134.5}
start: {x: -1.0018, y: -1.0158, theta_deg: 11.0}
field:
  kappa: 2.0
  a: 0.5
  lambda: auto      # smallest of 10, 100, … that keeps the room-to-disk map orientation-preserving
  rho0: auto        # model disk radius: the room's circumscribed radius (1.85·2^¼·… ≈ 1.98 m here)
controller:
  k1: 0.5
  k2: 5.0
  # Ten times better than the paper's ~12° (§6): end within 1 cm / 1°, aiming at half of that
  # (margin 0.5), the last few cm along the goal's axis, heading locked on (final_radius_m).
  arrival: {position_m: 0.01, heading_deg: 1.0, margin: 0.5, final_radius_m: 0.03}
limits: {v_max: 0.5, omega_max: 3.0, accel_max: 1.0, alpha_max: 8.0}
sim: {dt: 0.01, duration_s: 60.0}
