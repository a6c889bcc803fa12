# Scenario S1 with the numbers exactly as printed in section 5 of the paper:
# obstacle radius √0.2 ≈ 0.4472 at (0.4, 0.4). That disk contains the start
# (0.5, 0.7) and crosses the unit room boundary, so this world is invalid and
# robotd refuses it (exit 2). Kept as a regression check; use paper-s1.yaml.
world:
  room: {center: [0.0, 0.0], radius: 1.0}
  obstacles:
    - {center: [0.4, 0.4], radius: 0.4472135955}
goal: {x: 0.0, y: 0.0, theta_deg: 0.0}
start: {x: 0.5, y: 0.7, theta_deg: -90.0}
field: {kappa: 2.0}
