# Teachbot-01, 3-DOF anthropomorphic arm of J. L. Ramírez Arias, A. Rubiano Fonseca, "Modelamiento
# matemático de la cinemática directa e inversa de un robot manipulador de tres grados de libertad",
# Revista Ingeniería Solidaria 8(15):46-52, 2012 (Ramírez Arias & Rubiano Fonseca 2012).
# q = DH joint angles of Table 1, chi = (x, y, z) of the wrist point in m.  The paper is kinematic
# only: EVERY dynamic value below is an ASSUMPTION (estimated; see docs/SERIAL_ARMS.md), so are the
# drives.
robot: teachbot

model:
  d1: 0.28616               # Table 1 (m); the paper's eqs. 17-31 mix in mm (286.16)
  a2: 0.30226
  a3: 0.285                 # d1 + a2 + a3 = 0.873 m = the stated reach
  I1: 4.0e-3                # kg*m^2 about the vertical axis. ASSUMPTION: 1 kg turntable, r = 0.09 m
  m2: 0.40                  # kg. ASSUMPTION: aluminium upper arm + elbow drive
  lc2: 0.15113              # m from joint 2. ASSUMPTION: mid-link
  Ixx2: 1.0e-4              # kg*m^2 about the CoM, x2 along the link. ASSUMPTION
  Iyy2: 3.05e-3             # ASSUMPTION: slender rod, m2 a2^2 / 12
  Izz2: 3.05e-3
  m3: 0.30                  # kg. ASSUMPTION: forearm + gripper + 50 g payload (paper's capacity)
  lc3: 0.17                 # m from joint 3. ASSUMPTION: gripper moves the CoM outboard
  Ixx3: 1.0e-4
  Iyy3: 2.03e-3             # ASSUMPTION: m3 a3^2 / 12
  Izz3: 2.03e-3
  gravity: 9.81
  fv_pos: [0.0, 0.0, 0.0]   # ASSUMPTION: friction unknown, not modelled
  fv_neg: [0.0, 0.0, 0.0]
  fc_pos: [0.0, 0.0, 0.0]
  fc_neg: [0.0, 0.0, 0.0]

kinematics:
  working_mode: [1, -1]     # (shoulder, elbow): arm towards the target, elbow up (sin theta3 < 0)
  home_q: [0.0, 0.7853981633974483, -1.5707963267948966]   # chi = (0.41526, 0, 0.29836) m
  singularity_margin: 0.15  # min |sin theta3| and horizontal reach r / (a2 + a3)
  joint_limits:             # rad. ASSUMPTION: hobby-servo-like ranges
    lower: [-2.6, -0.6, -2.7]
    upper: [2.6, 2.6, 2.7]

protection:                 # enforced by the bridge whatever the controller commands (hw_bridge.protection)
  velocity_limit: [2.0, 2.0, 2.0]       # rad/s. ASSUMPTION: 7x the trajectory's fastest joint (0.28 rad/s)
  position_margin: [0.05, 0.05, 0.05]   # rad inside kinematics.joint_limits. ASSUMPTION
  # no singularity_guard: an open chain (its measures bound the workspace, not the mechanism)
  brake: damping                        # -brake_damping q_dot + the model's gravity (saturated at effort_limit)
  brake_damping: [1.0, 1.0, 1.0]        # N*m*s/rad. ASSUMPTION: damping ratio ~0.7 through the 40 Hz filter
  rest_velocity: [0.1, 0.1, 0.1]        # rad/s on every joint for 20 samples: at rest
  brake_time: 0.5                       # s
  hold: true                            # the arm falls with zero output: the brake holds it until enable / estop

actuators:
  - joint: theta1
    kind: revolute
    encoder_counts_per_rev: 2048   # ASSUMPTION: 512-line encoder, quadrature x4
    encoder_sign: 1
    transmission: 50.0       # ASSUMPTION: 50:1 gear motor
    torque_constant: 0.02    # N*m/A. ASSUMPTION
    amplifier_gain: 0.3      # A/V. ASSUMPTION (3 A at 10 V)
    peak_current: 3.0        # A. ASSUMPTION -> 3 N*m at the joint
    continuous_current: 1.5
    effort_limit: 2.5        # N*m
  - joint: theta2
    kind: revolute
    encoder_counts_per_rev: 2048
    encoder_sign: 1
    transmission: 50.0
    torque_constant: 0.02
    amplifier_gain: 0.3
    peak_current: 3.0
    continuous_current: 1.5
    effort_limit: 2.5        # static gravity torque up to about 1.6 N*m
  - joint: theta3
    kind: revolute
    encoder_counts_per_rev: 2048
    encoder_sign: 1
    transmission: 50.0
    torque_constant: 0.02
    amplifier_gain: 0.3
    peak_current: 3.0
    continuous_current: 1.5
    effort_limit: 2.5

daq:
  dac_bits: 14
  dac_volts: 10.0
  encoder_bits: 24

signal_processing:
  velocity_filter_hz: 40.0  # ASSUMPTION

simulation:
  substeps: 2
  coulomb_smoothing: 0.005
  initial_q: [0.0, 0.7853981633974483, -1.5707963267948966]

trajectory:                 # horizontal circle at the home height, entered smoothly from home
  kind: circle
  start: [0.4152555283196119, 0.0, 0.29836466304327985]
  center: [0.3552555283196119, 0.0, 0.29836466304327985]
  radius: 0.06
  omega: 1.0
  kappa: 10.0
  duration: 10.0

controllers:                # pose-space gains, ASSUMPTION (no adaptive law: no regressor)
  pd:                 {kp: [2000, 2000, 2000], kv: [40, 40, 40]}
  pid:                {kp: [2000, 2000, 2000], kv: [40, 40, 40], ki: [20000, 20000, 20000], integral_limit: [0.01, 0.01, 0.01]}
  pd_precompensation: {kp: [2000, 2000, 2000], kv: [40, 40, 40]}
  pd_plus:            {kp: [2000, 2000, 2000], kv: [40, 40, 40]}
  pd_compensation:    {kp: [2000, 2000, 2000], kv: [40, 40, 40]}
  computed_torque:    {kp: [2500, 2500, 2500], kv: [100, 100, 100]}
