# robotd config, every field explained. Values shown are the defaults where a
# field is optional. Units: metres, seconds, degrees in configs (radians inside).
# Unknown fields are errors (they are usually typos), reported with their path.

robot:
  id: robot1          # names logs, the Zenoh key space robotd/<id>/... and the Zenoh user robot-<id>;
                      # 1-64 letters, digits, _ or -, starting with a letter or digit
  radius: 0.0         # m; grows every obstacle and shrinks the room (configuration
                      # space) for the field, the validity checks and the clearance

world:                # required
  room:               # required: the area the robot must stay inside
    type: disk        # disk {center, radius}, or superellipse {center, a, b, n}:
    center: [0.0, 0.0]  #   ((x−xc)/a)^(2n) + ((y−yc)/b)^(2n) ≤ 1; n = 1 ellipse, n = 2 a
    radius: 1.0       #   rounded rectangle (a lab), larger n sharper corners (n ≤ 10)
  obstacles:          # list, may be empty; pairwise disjoint and strictly inside the room
    - type: circle    # circle {center, radius} or superellipse {center, a, b, n} (a table)
      center: [0.4, 0.4]
      radius: 0.2
  # Any superellipse makes this a star world: the room and obstacles are mapped onto a
  # disk world (Rimon–Koditschek translated scaling map); see field.lambda and field.rho0.
  # With a robot radius, superellipse semi-axes grow/shrink by it (an approximation of the
  # true offset; clearance is always measured on the real shapes).

goal:                 # required: the pose to reach, in the world frame
  x: 0.0
  y: 0.0
  theta_deg: 0.0

start:                # the simulated robot's initial pose (needed by `robotd sim`)
  x: 0.5
  y: 0.7
  theta_deg: -90.0

field:
  kappa: 2.0          # ≥ 1; navigation-function exponent. Too small leaves spurious
                      # local minima in cluttered rooms; very large flattens φ so
                      # obstacles are felt only very close to their surface
  a: 0.5              # 0.05 ≤ a < 1; dipole switch s_d = exp(a − a/(1−φ)²) (bounds: docs/config.md)
  lambda: auto        # star worlds only: λ of the map's switches. auto = the smallest of
                      # 10, 31.6, 100, … 1e15 with which the map is orientation-preserving and
                      # φ rises towards every wall; a world with none is refused at load.
                      # `robotd check` verifies a given value and suggests one
  rho0: auto          # star worlds only: model disk radius; auto = the room's circumscribed
                      # radius (smaller folds the map near the walls)
  dilation: 2.0       # 1..10; early alignment (docs/math.md §6): the dipole turns ∇φ by the angle
                      # of (x, μy) in the goal frame instead of (x, y), which bends the paths so the
                      # robot joins the goal's x-axis early and arrives with its heading. 1 = the
                      # paper's field exactly. Larger aligns sooner but wants k1·(1+μ) well below k2
                      # and is more sensitive to position noise near the goal. Chosen by
                      # bench/bench_dilation.py (lab-s3, 200 random starts, limits applied, all
                      # arrive, no collisions): heading error at arrival p95/max 4.31°/5.00° →
                      # 0.93°/2.63° (ideal plant), 4.84°/5.74° → 2.34°/3.40° (0.15 s lag, 30 % slip,
                      # 1 mm / 0.3° mocap noise); arrival time p50 +3 %
  dilation_radius: 0.05  # m, ≥ 0; inside it the dilation fades back to 1, so the last centimetres
                      # are the paper's field, half as sensitive to mocap noise; 0 = dilate all the way

controller:
  k1: 1.0             # > 0; v = σ k1 tanh(‖q‖)
  k2: 10.0            # > 0; heading gain, keep k2 ≫ k1 (time-scale separation)
  omega_max: 20.0     # rad/s; bound on ω. Exceeding it scales v and ω together
                      # (same path curvature), so the robot never turns in place
  arrival:            # the mission ends when both hold (docs/hardware-path.md, "Arrival")
    position_m: 0.02
    heading_deg: 3.0
    margin: 1.0       # 0 < margin ≤ 1: end at once inside margin × the tolerance (the target);
                      # inside the tolerance but not the target, end after settle_s. The lab
                      # configs use 0.5: a mission ends inside its tolerance with margin
    window_s: 0.1     # errors averaged over this long first (one noisy frame must not end it)
    settle_s: 2.0     # inside the tolerance this long without reaching the target: arrived
    coast_s: 0.0      # heading judged at rest: error + commanded ω × coast_s (the drive's spin-down)
    final_radius_m: 0.0  # > 0: within this distance, drive along the goal's x-axis with the
                      # heading held on the goal's instead of following the field's reference
                      # (singular at the goal, paper §6); lab-s3 uses 0.03
    final_gain: 2.0   # 1/s, of that final approach (v = −g·x, ω = −g·heading error)
  hybrid:             # eq. 6 / Definition 1: back into the goal from its right side
    enabled: false
    a_prime: 10.0     # switch parameter of the reverse region R = {x·s_d(q; a′) > ε}; > field.a
    epsilon: 0.05     # > 0
    delta_s: 0.5      # ≥ 0; seconds in R with forward speed before σ flips to −1

limits:               # `robotd run`: applied between controller and drive
  v_max: 0.5          # m/s
  omega_max: 3.0      # rad/s
  accel_max: 1.0      # m/s²
  alpha_max: 8.0      # rad/s²
                      # v and ω are scaled by one common factor (same path curvature);
                      # only when no common factor meets the acceleration bounds from
                      # the previous command is each axis rate-limited on its own

loop:                 # `robotd run`
  rate_hz: 100        # fixed tick rate, absolute deadlines (1..2000)
  pose_timeout_s: 0.1 # a pose older than this stops the wheels until a fresh one arrives (≤ 10)
  startup_timeout_s: 2.0   # no pose at all by then: fault, with the source's diagnosis (≤ 600)
  mission_timeout_s: 60.0  # not arrived by then: stop, reason "timeout", exit 1 (≤ 86400)
  resume_after_stale: true # false: a stale pose aborts the mission instead of holding until poses return
  stall_window_s: 3.0      # no progress for this long: stop, reason "stalled", the detail says why
                           # (e.g. "held by a stale pose", "commands below the drive's resolution"); 0: off
  stall_progress_m: 0.002  # progress = the best distance to the goal improving by this much, …
  stall_progress_deg: 0.5  # … or the best heading error by this much, or the robot moving on 10 × stall_progress_m
  realtime_priority: 0     # 1..99: during a mission the loop's thread runs SCHED_FIFO at this priority, so
                           # other programs on the PC cannot delay a tick; needs root, CAP_SYS_NICE or an rtprio limit (refused
                           # at start otherwise, naming this field). 0: normal scheduling (docs/hardware-path.md)

monitors:             # `robotd run`: safety checks beyond stale pose and free space
  motion:             # does the robot do what it is told? Compares the motion seen in the poses with
                      # the commands sent; a persistent disagreement stops the wheels and ends the
                      # mission as a fault naming the likely cause (channels swapped, a sign inverted,
                      # wrong wheel kinematics, not moving)
    enabled: true
    window_s: 0.25    # observation window for the observed speeds
    lag_s: 0.15       # at least the real command-to-motion lag (actuator lag + latency): any lag from 0
                      # to this is accepted as normal
    persist_s: 0.15   # a symptom must last this long (and be seen in 4 windows) before it trips
    stuck_s: 1.0      # "not moving although commanded" must last this long
    v_min: 0.05       # m/s: slower commands are not judged
    omega_min: 0.3    # rad/s: slower turns are not judged
    ratio_max: 1.12   # observed/commanded above this is "faster than commanded"
    v_noise: 0.02     # m/s and rad/s of measurement noise allowed on top
    omega_noise: 0.1
    earn_s: 0.2       # speed is earned: until each axis (forward, turning) has been seen to obey for this
                      # long, commands are capped (curvature kept) at earn_v / earn_omega; 0 = no cap
    earn_v: 0.1       # m/s: the forward cap until then
    earn_omega: 0.5   # rad/s: the turn cap until then
  frozen:             # new frames repeating one pose bit for bit while the wheels are commanded to move
                      # (a stuck mocap bridge) hold the wheels until the pose changes (docs/mocap.md)
    enabled: true
    travel_m: 0.005   # trips once the commands since would have moved the robot this far,
    turn_deg: 3.0     # or turned it this much,
    window_s: 0.15    # or the wheels were commanded to move this long (at most 1 s)
    min_frames: 2     # new frames repeating the pose before any of these may trip
    v_min: 0.01       # m/s and rad/s: slower commands do not count towards window_s
    omega_min: 0.05

# pose_source: {type: replay, file: logs/robot1-….mcap, stream: pose/raw}  # a recorded run's poses

pose_source:          # `robotd run`: which installed pose source, and its options
  type: sim           # entry point in group robotd.pose_sources; an unknown name lists the installed ones
  rate_hz: 100        # sim: pose stream rate (≤ 10000)
  noise_m: 0.0        # sim: Gaussian position noise (σ, m), seeded by sim.seed
  noise_deg: 0.0      # sim: Gaussian heading noise (σ, degrees)
  latency_s: 0.0      # sim: delivery delay of each pose

# pose_source:        # a Vicon Tracker "UDP Object Stream" instead of the simulation
#   type: vicon_udp
#   bind: 127.0.0.1:51001        # HOST:PORT to listen on (numeric IP; IPv6 as [::1]:51001)
#   object: robot1               # the robot's object name in Tracker (≤ 24 bytes)
#   allow_from: [127.0.0.0/8, ::1/128]   # datagrams from other addresses are dropped and counted.
#                                        # A filter, not authentication: UDP source addresses are forgeable
#   mocap_to_world: {x: 0.0, y: 0.0, yaw_deg: 0.0, scale: 0.001}   # p_W = R(yaw)·(scale·p_mocap) + (x, y)
#   resync_frames: 5             # out-of-sequence frames (Tracker restart, a jump) in sequence with each
#                                # other before the frame numbering follows them (2..1000); see docs/mocap.md
#   frame_rate_hz: 100           # Tracker's camera rate: the outlier gate times poses by frame number / rate
#                                # (the mocap's own clock) instead of their arrival; omit for arrival timing

# pose_source:        # OptiTrack Motive over NatNet 3.0–4.1 (docs/mocap.md: Motive's streaming settings)
#   type: natnet
#   server: 10.0.0.5:1510        # Motive's address and command port (unicast requests; never a group address)
#   mode: unicast                # or multicast (frames from the group on the data port, e.g. 1511)
#   multicast_group: 239.255.42.99   # multicast only: Motive's group
#   local: 0.0.0.0:0             # interface:port robotd receives on (multicast: the data port, 0.0.0.0:1511)
#   rigid_body: robot1           # the rigid body's name in Motive (or rigid_body_id: its streaming id)
#   up_axis: y                   # Motive's default Y-up; z when Motive streams Z-up
#   natnet_version: "4.1"        # frame layout until the server's reply says which (3.0, 3.1, 4.0, 4.1)
#   mocap_to_world: {x: 0.0, y: 0.0, yaw_deg: 0.0, scale: 1.0}   # NatNet sends metres
#   resync_frames: 5

# pose_source:        # Qualisys QTM's real-time server, through Qualisys's qtm-rt SDK
#   type: qtm
#   host: 10.0.0.6:22223         # QTM's address and little-endian RT port (base port 22222 + 1)
#   body: robot1                 # the 6DOF body's name in QTM
#   mocap_to_world: {x: 0.0, y: 0.0, yaw_deg: 0.0, scale: 0.001}   # QTM sends millimetres
#   resync_frames: 5

# pose_source:        # libmotioncapture (pip install 'robotd[motioncapture]'; x86_64 only): VRPN, Vicon SDK …
#   type: motioncapture
#   system: vrpn                 # libmotioncapture's backend: vicon, optitrack, qualisys, vrpn, mock …
#   hostname: 10.0.0.7           # the mocap server
#   rigid_body: robot1
#   options: {}                  # other libmotioncapture options, strings
#   mocap_to_world: {x: 0.0, y: 0.0, yaw_deg: 0.0, scale: 1.0}

# pose_source:        # a ROS 2 mocap driver's topic, read as rmw_zenoh does (no ROS installed; docs/ros2.md)
#   type: ros2_pose
#   topic: /mocap/corobot/pose   # absolute, or relative to ros2.namespace
#   msg: PoseStamped             # PoseStamped (mocap4ros2, vrpn_mocap, motion_capture_tracking) | Odometry
#   time: auto                   # auto: header.stamp when it agrees with the arrival (clocks synchronised),
#                                # else the arrival | header | arrival
#   stamp_tolerance_s: 0.05      # auto: how far behind the arrival header.stamp may be and still be used
#   mocap_to_world: {x: 0.0, y: 0.0, yaw_deg: 0.0, scale: 1.0}   # as vicon_udp's, in metres

outliers:             # `robotd run`: spike rejection between pose source and controller
  enabled: true
  v_max: 1.25         # m/s a pose may imply; default 1.5·limits.v_max + 0.5
  omega_max: 6.5      # rad/s; default 1.5·limits.omega_max + 2
  noise_m: 0.005      # σ of position measurements
  noise_deg: 1.0      # σ of heading measurements
  k_sigma: 4.0        # gate width in σ
  confirm_frames: 5   # at start-up, this many mutually consistent frames before any is trusted (1..100);
                      # also: a second track of this many frames holds the wheels
  reacquire_frames: 25  # a second track this long is decided: adopted only if the robot's commanded motion
                        # since the last accepted pose explains the jump, else the mission ends `fault` (2..1000)

drive:                # `robotd run`: which installed drive sink, and its options
  type: mock          # entry point in group robotd.drive_sinks
  lag_s: 0.0          # mock: first-order actuator lag of the simulated base
  slip: 0.0           # mock: fraction of the commanded turn rate lost to skid (0 ≤ slip < 1)
  # record: calls.jsonl   # mock: write every call (t, send|stop, v, ω, true x, y, θ) on exit

# drive:              # a CoroWare base over its Serializer/Element board
#   type: coroware_serial
#   port: /dev/ttyUSB0         # required; `robotd mock-firmware` prints a pty path to try it
#   baud: 19200                # the board's default; a mogo round trip is ~13 ms at 19200
#                              # standard rates only: 2400, 4800, 9600, 19200, 38400, 57600, 115200
#   reply_timeout_s: 0.1       # no prompt by then: fault (default max(0.1 s, 3× a mogo round trip at baud))
#   handshake_timeout_s: 1.0   # the `fw` handshake at open and after a fault (default max(1 s, 10× reply_timeout_s))
#   unreachable_timeout_s: 1.0 # with resume_after_fault: no working link for this long ends the mission (fault)
#   watchdog_periods: 20       # a thread sends `stop` if the loop hands over no command for this many loop
#                              # periods while the wheels may move (0 = off); see docs/serial.md
#   resend_s: 0.1              # re-send the current command this often (the board has no timeout)
#   resume_after_fault: false  # true: after a fault and reconnect, keep driving the mission
#   vpid: "2:0:5:45"           # optional: set velocity PID P:I:D:A at the handshake (four integers 0-65535)
#   stop_retry_s: 3.0          # at the end, how long a stop the board has not confirmed is retried
#   wheel_diameter_m: 0.1
#   ticks_per_rev: 624         # encoder ticks per wheel revolution
#   pid_period_s: 0.016667     # the vpid loop period: mogo values are ticks per period
#   track_width_m: 0.3
#   track_multiplier: 1.875    # skid-steer: effective track = width × this (calibrate it)
#   left_channel: 1            # which mogo channel is the left side
#   sign_1: 1                  # per-channel sign (+1/−1) so that positive is forward
#   sign_2: -1
#   max_ticks: 127             # board limit on |mogo value|; saturation keeps the curvature
#   subtick: true              # carry each wheel's rounding residual into the next mogo, so commands
#                              # finer than one tick (0.0302 m/s here) arrive on average; false: plain
#                              # rounding (a slow final approach then sends mogo 1:0 2:0 and stalls)

# drive:              # any ROS 2 diff-drive base (diff_drive_controller, TurtleBot) via rmw_zenoh (docs/ros2.md)
#   type: ros2_twist
#   topic: /cmd_vel            # absolute, or relative to ros2.namespace
#   stamped: true              # TwistStamped (Jazzy's diff_drive_controller, TurtleBot 3 Jazzy) | false: Twist
#   frame_id: base_link        # header.frame_id of the stamped command
#   wait_s: 5.0                # at open, how long to wait for the base's subscription in the ROS graph;
#                              # none by then: exit 1, nothing sent

# ros2:               # the ROS 2 graph the ros2_* adapters and telemetry.ros2 join (one shared session)
#   domain_id: 0               # ROS_DOMAIN_ID (0..232)
#   connect: [tcp/127.0.0.1:7447]   # the robot's rmw_zenohd router; robotd is its client
#   allow_network: false       # a router off this machine must be allowed explicitly
#   namespace: /               # robotd's node namespace; relative topics resolve in it
#   node: robotd_corobot       # default robotd_<robot.id>
#   # zenoh_config: zenoh/ros2-client.json5   # credentials/TLS if the router asks for them

telemetry:            # Zenoh bus and MCAP log (`robotd run`, `serve`, `demo`); threat model: docs/security.md
  enabled: true
  mode: peer          # peer | client | router (Zenoh session mode); on a lab network: client of the router
  listen: [tcp/127.0.0.1:7447]   # loopback by default; the local CLI connects here unconfigured.
  #                   # [] is refused (Zenoh would listen on every interface); mode: client listens
  #                   # nowhere unless given endpoints here
  connect: []         # e.g. [tcp/127.0.0.1:7447] to join a router (a fleet, a ground station)
  allow_network: false  # endpoints off this machine (listen or connect) are refused unless true;
  #                   # then zenoh_config must authenticate: credentials to connect, a users file and an
  #                   # access_control list to listen, and no shipped "change-me" password
  # zenoh_config: zenoh/robot-r1.json5  # a Zenoh JSON5 file loaded first: credentials, TLS,
  #                                   # access control (see configs/zenoh/). Relative to this file.
  #                                   # A robot-<id> login must match robot.id.
  record: true        # embedded recorder: this robot's key space → <log_dir>/<robot>-<UTC>.mcap
  log_dir: logs
  queue_size: 10000   # recorder queue; what does not fit is dropped and counted (diagnostics)
  ros2: false         # true: also be the ROS 2 node ros2.node publishing ~/pose, ~/cmd, ~/goal, ~/world
  #                   # (ros2 topic echo, rviz2); needs the `ros2` section's router (docs/ros2.md)
  # foxglove:         # live view in the Foxglove app (off unless this section is here; --foxglove[=HOST:PORT])
  #   listen: 127.0.0.1:8765   # loopback only: the Foxglove WebSocket protocol has no authentication
  #   enabled: true            # (watch from another machine through `ssh -L 8765:127.0.0.1:8765 robot`)
  # Zenoh multicast scouting is always off: peers and clients connect explicitly.

plant:                # the simulated robot of `robotd sim` and `robotd demo` (docs/hardware-path.md)
  model: ideal        # preset: ideal (sim's default: exact unicycle, true pose every tick) or
                      # hardware (demo's default, `robotd sim --plant hardware`): the values in ()
  quantise: false     # (true) the drive's integer ticks per PID period, from the drive section's
                      # wheel kinematics (CoroBot defaults otherwise), sub-tick as drive.subtick
  baud: 0             # (19200) serial line: one command at a time, newest wins, 10 bits/char; 0: none
  latency_s: 0.0      # (0) command → wheels beyond the line's own transmission time
  lag_s: 0.0          # (0.15) first-order actuator time constant
  slip: 0.0           # (0.3) fraction of the commanded turn rate lost to skid
  mocap_rate_hz: 0    # (100) pose frames per second, through the outlier gate; 0: true pose every tick
  noise_m: 0.0        # (0.001) σ of each position coordinate
  noise_deg: 0.0      # (0.3) σ of heading
  spikes: false       # (true) Fig. 9 outliers: 10 frames at start-up, then 0.5 % of frames
  # seed: 0           # noise and spikes; default sim.seed

# room:               # several robots in one room (docs/math.md §9); absent: this robot is alone
#   peers:            # the other robots: id and footprint radius (their start/goal: for `robotd sim`)
#     - {id: r2, radius_m: 0.15, start: {x: 1.3, y: 0.7, theta_deg: 180}, goal: {x: -1.3, y: 0.7, theta_deg: 180}}
#   # file: room.yaml # instead of peers: a file every daemon reads, `robots:` with every robot (this one too)
#   margin_m: 0.05    # a peer's disc radius = own radius + the peer's + this (+ the stale margin)
#   peer_timeout_s: 0.3  # no pose for this long: the peer is stale
#   stale_growth: {speed_floor_mps: 0.2, cap_m: 1.0}  # stale margin = min(cap_m, age × max(speed, floor))
#   unknown_peer: hold   # a peer never heard: hold the mission until heard, or refuse it
#   separation_hold_m: 0.1  # the separation monitor holds the wheels below this (distance − footprints)
#   priority: id      # of two robots the one whose id sorts first has priority; the other yields
#   pass: {keep_right_m: 0.25, yield_m: 0.1}  # the pass rule (docs/math.md §9.4)

sim:                  # `robotd sim`
  dt: 0.01            # s, control period (zero-order hold, exact unicycle integration; 1e-4..0.1)
  duration_s: 20.0    # s, mission timeout in simulated time (≤ 3600; duration_s / dt ≤ 200,000 steps)
  seed: 0             # for simulated noise, also in `robotd run` (same config + seed ⇒ same log)
