# The S1 mission (see paper-s1.yaml) run by the daemon: `robotd run configs/sim.yaml`.
# Simulated pose source and mock drive, real-time clock (add --speed N to run faster).
robot:
  id: sim1
world:
  room: {center: [0.0, 0.0], radius: 1.0}
  obstacles:
    - {center: [0.4, 0.4], radius: 0.2}
goal: {x: 0.0, y: 0.0, theta_deg: 0.0}
start: {x: 0.5, y: 0.7, theta_deg: -90.0}
field: {kappa: 2.0, a: 0.5}
controller:
  k1: 1.0
  k2: 10.0
  # end within 0.5 cm / 1° (aiming at half), the last 2 cm along the goal's axis; see configs/lab-s3.yaml
  arrival: {position_m: 0.005, heading_deg: 1.0, margin: 0.5, final_radius_m: 0.02}
limits:
  v_max: 1.0          # the paper's v = k1·tanh(‖q‖) never exceeds k1 = 1 m/s
  omega_max: 20.0
  accel_max: 20.0
  alpha_max: 400.0
loop: {rate_hz: 100, pose_timeout_s: 0.1, mission_timeout_s: 30}
pose_source: {type: sim, rate_hz: 200}
drive: {type: mock}
