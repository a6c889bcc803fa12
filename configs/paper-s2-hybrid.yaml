# Scenario S2 of Valbuena & Tanner (Fig. 6): the S1 world under the hybrid
# controller (eq. 6, Definition 1). The start lies inside the reverse region
# R = {q : x·s_d(q; a′) > ε} right of the goal, so the robot backs in instead of
# turning round.
robot:
  id: s2
world:
  room: {center: [0.0, 0.0], radius: 1.0}
  obstacles:
    - {center: [0.4, 0.4], radius: 0.2}
goal: {x: 0.0, y: 0.0, theta_deg: 0.0}
start: {x: 0.2, y: 0.05, theta_deg: 0.0}
field: {kappa: 2.0, a: 0.5}
controller:
  k1: 1.0
  k2: 10.0
  hybrid:
    enabled: true
    a_prime: 5.0    # R spans x ∈ (0.025, 0.26) on the goal's x-axis in this world
    epsilon: 0.02
    delta_s: 0.5    # the paper's δ: time in R with forward speed before σ flips to −1
sim: {dt: 0.01, duration_s: 10.0}
