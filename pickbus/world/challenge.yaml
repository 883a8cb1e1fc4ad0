# The Pick and Place Challenge world: THE one world configuration of pickbus.
# Every challenge number comes from /work/shared/challenge.md (course world, 2022-2025 edition).
# Units: metres, radians, seconds, kilograms, newtons. Frames: "world" unless the key says "base".
# Angles that are fractions of pi are written in decimals; the fraction is in the comment.
version: 1

frames:
  world: "origin at the turntable centre, on the floor; z up"
  base: "panda_link0 of a team's robot; yaw 0, so y_base = y_world - y_robot"
  tcp: "hand tool centre point: 0.1034 past the flange, rotated -pi/4 about the flange z"
  camera: "OpenCV optical frame of the eye-in-hand camera: x right, y down, z forward"

floor_z: 0.0                      # the floor plane (world origin is on the floor)

teams:
  red:
    base_pos: [0.0, -0.990, 0.0]  # panda_link0 origin, world
    base_yaw: 0.0                 # both robots face +x
    static_platform_xy: [0.562, -1.159]   # base frame (0.562, -0.169)
    goal_platform_xy: [0.562, -0.821]     # base frame (0.562, +0.169)
    # goal_platform_xy: [0.562, -0.731]   # the report's goal position (alternative option)
  blue:
    base_pos: [0.0, 0.990, 0.0]
    base_yaw: 0.0
    static_platform_xy: [0.562, 1.159]    # base frame (0.562, +0.169)
    goal_platform_xy: [0.562, 0.821]      # base frame (0.562, -0.169)
    # goal_platform_xy: [0.562, 0.731]    # the report's goal position (alternative option)

table:                            # one per team, centred under its base
  size: [1.524, 0.762, 0.04]      # x, y, thickness
  top_z: 0.0

platform:                         # static-block and goal platforms (square tops)
  size: [0.25, 0.25]              # x, y of the top surface
  top_z: 0.200

turntable:                        # shared by both teams
  centre_xy: [0.0, 0.0]
  radius: 0.3048                  # upper disk
  thickness: 0.01
  top_z: 0.200
  speed: 0.0523                   # rad/s, counter-clockwise seen from above (+z) is positive

blocks:
  edge: 0.0508                    # cube edge (2 in)
  mass: 0.10
  friction: 1.0                   # sliding friction coefficient
  static_rgb: [0.62, 0.62, 0.62]  # grey
  dynamic_rgb: [0.95, 0.82, 0.15] # yellow
  static:                         # per team, on its static platform
    per_team: 4                   # 2 x 2 grid
    grid_offset: 0.0635           # grid at platform centre +- this in x and y
    noise: 0.0125                 # uniform +- in x and y
  dynamic:                        # on the turntable, shared
    count: 8
    radius: 0.2413                # nominal radius from the turntable centre
    radius_noise: 0.02            # uniform +-
    angle_jitter: 0.19634954084936207   # pi/16: angle_i = (2 pi / count) * (i + u), u in [-j, +j]
  orientation:                    # R = Rz(yaw) Ry(pitch) Rx(roll)
    roll_pitch_choices: [0.0, 1.5707963267948966, 3.141592653589793]   # {0, pi/2, pi}
    yaw_range: [0.0, 6.283185307179586]                                 # [0, 2 pi)

tags:
  family: tag36h11
  edge: 0.0377                    # edge of the tag's black square on the cube face
  texture_px: 128                 # texture pixels per cube face (edge)
  faces: ["+x", "-x", "+y", "-y", "+z", "-z"]   # face index -> outward normal in the block frame
  # Block ids: red static 0-3, blue static 4-7, dynamic 8-15 (list order below).
  # Tag id lists give the six tags of one block in `faces` order.
  static_ids:
    red:
      - [0, 1, 2, 3, 4, 5]
      - [6, 7, 8, 9, 10, 11]
      - [12, 13, 14, 15, 16, 17]
      - [18, 19, 20, 21, 22, 23]
    blue:
      - [24, 25, 26, 27, 28, 29]
      - [30, 31, 32, 33, 34, 35]
      - [36, 37, 38, 39, 40, 41]
      - [42, 43, 44, 45, 46, 47]
  dynamic_ids:
    - [100, 101, 102, 103, 104, 105]
    - [106, 107, 108, 109, 110, 111]
    - [112, 113, 114, 115, 116, 117]
    - [118, 119, 120, 121, 122, 123]
    - [124, 125, 126, 127, 128, 129]
    - [130, 131, 132, 133, 134, 135]
    - [136, 137, 138, 139, 140, 141]
    - [142, 143, 144, 145, 146, 147]

camera:                           # eye-in-hand, one per robot
  width: 800                      # px
  height: 448                     # px
  hfov_deg: 78.0                  # horizontal field of view (fx = fy ~ 494 px)
  rate_hz: 30.0
  # T_ee_camera: camera optical frame (OpenCV) in the hand TCP frame, as in the course simulation.
  T_ee_camera:
    - [0.0, -1.0, 0.0, 0.05]
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, 0.0, 1.0, -0.06]
    - [0.0, 0.0, 0.0, 1.0]

overview_camera:                  # fixed camera looking at the whole arena (a project choice)
  pos: [2.1, 0.0, 1.6]
  lookat: [0.2, 0.0, 0.1]
  fovy_deg: 55.0
  width: 1280
  height: 720

mid_camera:                       # fixed depth camera between the teams (challenge facts: "a fixed overhead depth
                                  # camera at world (0.8, 0, 0.5)"): the course's final.world "kinect", which its
                                  # ObjectDetector.get_mid_rgb / get_mid_depth read; values as that world gives them
  pos: [0.8, 0.0, 0.5]            # world, m: beside the turntable on +x, midway between the teams
  rpy: [0.0, 0.5, 3.1415]         # the SDF pose of the sensor link (x forward, z up), R = Rz(yaw) Ry(pitch) Rx(roll):
                                  # facing -x (yaw 3.1415, the course's pi) and 0.5 rad (28.6 deg) down: the image
                                  # centre is the turntable top at x = 0.25, the whole disk is in view (image 5-52 deg
                                  # below the horizon, the disk 15-31 deg; +-30 deg across, the disk +-22 deg); the
                                  # platforms are not (their nearest corners 62 deg off axis)
  width: 640                      # px (the course's depth sensor image)
  height: 480                     # px
  hfov_deg: 60.0                  # horizontal_fov 1.047198 rad: fx = fy = 554.26 px, vertical FOV 46.8 deg
  rate_hz: 10.0                   # Hz of sim time: half the course sensor's update_rate (20), half the rendering
                                  # cost; `pickbus sim --mid-rate 20` gives the course's rate
  depth_range: [0.5, 3.0]         # m along the optical axis: the course's openni plugin gives NaN nearer than its
                                  # pointCloudCutoff (0.5), the sensor's far clip is 3.0; outside it depth is NaN

panda:                            # Franka Emika Panda, published control parameters
  joint_lower: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
  joint_upper: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
  velocity_limit: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]         # rad/s
  acceleration_limit: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]           # rad/s^2
  jerk_limit: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]  # rad/s^3
  torque_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]                # N m
  # Modified DH (Craig): rows [alpha_{i-1}, a_{i-1}, d_i] for joints 1..7, then the flange.
  dh_modified:
    - [0.0, 0.0, 0.333]
    - [-1.5707963267948966, 0.0, 0.0]      # -pi/2
    - [1.5707963267948966, 0.0, 0.316]     # pi/2
    - [1.5707963267948966, 0.0825, 0.0]    # pi/2
    - [-1.5707963267948966, -0.0825, 0.384]
    - [1.5707963267948966, 0.0, 0.0]
    - [1.5707963267948966, 0.088, 0.0]
    - [0.0, 0.0, 0.107]                    # flange
  tcp_offset: 0.1034              # TCP along the flange z
  tcp_yaw: -0.7853981633974483    # -pi/4 about the flange z
  neutral: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  gripper:                        # Franka Hand
    width_min: 0.0                # total opening of both fingers
    width_max: 0.08
    max_force: 70.0               # continuous grasp force
    held_width: [0.040, 0.060]    # a block is held when the width is inside this band (report)

match:
  duration: 240.0
  static_value: 10                # points = value x altitude (mm of block centre above goal top)
  dynamic_value: 20

perturb:                          # uniform +- ranges, applied only when requested (hidden truth)
  camera_pos: 0.01                # eye-in-hand camera extrinsics, translation per axis
  camera_rot_deg: 2.0             # and rotation per axis (about the camera frame axes)
  platform_height: 0.005          # each static / goal platform top, and the turntable top
  goal_xy: 0.01                   # goal platform position per axis
  turntable_speed_frac: 0.30      # actual speed = nominal x (1 + u)
  turntable_centre: 0.01          # turntable centre per axis (dynamic blocks move with it)

realism:                          # sim-to-real effects: `--realism off|typical|harsh` (sim only, hidden
                                  # from the services like perturb). Magnitudes and their sources: README,
                                  # "Realism levels". Values below are `typical`; `harsh` = camera and robot
                                  # effects x harsh_factor plus the sun from harsh_light_dir.
  harsh_factor: 2.0
  harsh_light_dir: [0.7, -0.5, -0.5]   # low side light (direction the light travels, world)
  harsh_light_diffuse: 0.75
  camera:
    read_noise_dn: 1.5            # DN std at 8 bit (small-pixel CMOS webcam, EMVA 1288 style figures)
    shot_gain_dn: 0.05            # DN per electron (~5,000 e- full well over 255 DN): var = 0.05 x signal
    exposure_s: 0.008             # 8 ms: an indoor webcam's auto exposure under lab lighting
    blur_depth_m: 0.35            # the camera's translation blurs a scene about this far (the work distance)
    light_amplitude: 0.08         # +-8 % exposure / light level drift (auto exposure hunting, daylight)
    light_period_s: [47.0, 113.0]
    distortion: [-0.06, 0.03, 0.0004, -0.0003, 0.0]   # plumb_bob, mild barrel of a ~78 deg HFOV webcam lens
    jpeg_quality: 80              # MJPEG webcams stream at ~75-85 quality
    latency_s: [0.030, 0.080]     # exposure to arrival over USB + driver (UVC webcams, measured 30-80 ms)
    drop_probability: 0.01        # one frame in 100 lost (USB bandwidth, driver queue)
  robot:
    q_noise_rad: 0.00005          # joint position: 1 sigma of the encoders' reading noise
    dq_noise_rad_s: 0.002         # joint velocity (differentiated positions at 1 kHz, filtered)
    tau_ext_noise_nm: 0.05        # libfranka tau_ext_hat_filtered: 1 sigma after its filter
    tau_ext_bias_nm: 0.3          # per-joint constant offset of the model-based external torque estimate
    gripper_width_noise_m: 0.0001 # Franka Hand width reading
  world:
    block_friction_frac: 0.20     # +-20 % sliding friction per block (wood / printed cubes, pads)
    block_mass_frac: 0.20         # +-20 % mass per block
    turntable_drift_frac: 0.03    # the turntable's speed drifts +-3 % (DC motor under load)
    turntable_drift_period_s: [71.0, 29.0]

sim:                              # simulation choices (not challenge facts)
  timestep: 0.002                 # s
  turntable_mass: 2.0             # kg, upper disk
  turntable_kv: 500.0             # N m s / rad, velocity actuator gain (a 0.25 N m drag costs 1 % of the speed)
  gripper_kp: 10000.0             # N / m on the finger-split tendon: force saturates at the limit
  gripper_kv: 100.0               # N s / m
  gripper_speed: 0.1              # m/s, max opening rate the finger target is ramped at (Franka Hand)
  contact_condim: 4               # cubes and finger pads: sliding + torsional friction
  torsional_friction: 0.005       # m
  rolling_friction: 0.0001        # m
  contact_solref: [0.004, 1.0]    # cubes and finger pads: stiff (timeconst >= 2 x timestep), damping ratio
  contact_solimp: [0.95, 0.99, 0.001]   # impedance: little penetration, little creep in the grasp
  impratio: 10.0                  # friction-to-normal impedance ratio (firm, non-slipping grasp)
  cone: elliptic                  # friction cone: pyramidal | elliptic
  eye_low_poly_arms: true         # eye cameras (and the middle camera) draw the arms' collision meshes (5x
                                  # faster in software GL; an eye camera never sees its own arm, only the far robot)
  overview_low_poly_arms: true    # the overview camera (the video, pickbus demo) draws them so too: 35 -> 18 ms a
                                  # 1280 x 720 frame on the CPU, 20 s of a demo's 240 s match
  render_samples: 0               # offscreen multisampling (MSAA); 0 is ~2x faster in software GL
  block_clearance: 0.0005         # blocks start this far above their support
  sleep: true                     # MuJoCo island sleeping: a block at rest skips the physics until something
                                  # awake touches it (an arm, a falling block; arms and the turntable never sleep):
                                  # a seed-1 match's physics 28.6 -> 14.0 s (contacts 92 -> 25 a step); other
                                  # physics than without it, so other command hashes (SimCell.forward wakes all)
