# A sphere world built to have a spurious local minimum with κ = 2 (at about
# (−0.056, −0.811)): `robotd check` must report it and suggest a larger κ.
world:
  room: {center: [0.0, 0.0], radius: 1.0}
  obstacles:
    - {center: [0.6286, -0.4724], radius: 0.1458}
    - {center: [-0.1201, 0.6634], radius: 0.0902}
    - {center: [0.1204, -0.2108], radius: 0.1178}
    - {center: [-0.4656, -0.4263], radius: 0.2150}
goal: {x: -0.0713, y: 0.2341, theta_deg: -116.0}
field: {kappa: 2.0}
