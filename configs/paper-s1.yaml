# Scenario S1 of Valbuena & Tanner (Figs. 4–5): unit disk room, one obstacle,
# start behind the obstacle, goal at the origin. The paper prints the obstacle
# radius as √0.2, which is impossible (see paper-s1-as-printed.yaml); the
# reproduction uses 0.2 (spec/control.md §6).
robot:
  id: s1
world:
  room: {center: [0.0, 0.0], radius: 1.0}
  obstacles:
    - {center: [0.4, 0.4], radius: 0.2}
goal: {x: 0.0, y: 0.0, theta_deg: 0.0}
start: {x: 0.5, y: 0.7, theta_deg: -90.0}
field: {kappa: 2.0, a: 0.5, dilation: 1}  # the paper's own field (Fig. 5); robotd's default dilates it (docs/math.md)
controller:
  k1: 1.0
  k2: 10.0
sim: {dt: 0.01, duration_s: 10.0}
