# 2-DOF serial arm of C. Campos-Caldera, C. Campos-Caldera, A. Haynes, J. E. Alderete-Alderete,
# "Modelo matemático completo para Robots Seriales", Revista de Ingeniería Tecnológica 1(3):18-26,
# 2017 (Campos-Caldera et al. 2017), moving in a VERTICAL plane with gravity along -y.  Joints are
# the MOTOR angles q = (theta1, theta2 - theta1) and efforts the motor torques (docs/SERIAL_ARMS.md).
# Every value the paper does not give is marked ASSUMPTION: replace it with the
# prototype's data before trusting a hardware run.
robot: serial2r

model:                      # paper, section "Simulacion y Animacion" (m, kg, kg*m^2, m/s^2)
  l1: 0.40
  l2: 0.40
  lc1: 0.20                 # ASSUMPTION: CoM at mid-link (the paper names lc_i but gives no value)
  lc2: 0.20                 # ASSUMPTION
  m1: 3.03
  m2: 6.20
  I1: 0.0                   # the paper neglects I_izz ("small") in its simulations; we follow it
  I2: 0.0
  gravity: 9.81
  fv_pos: [0.0, 0.0]        # N*m*s/rad. ASSUMPTION: the paper models no friction
  fv_neg: [0.0, 0.0]
  fc_pos: [0.0, 0.0]        # N*m. ASSUMPTION
  fc_neg: [0.0, 0.0]

kinematics:
  working_mode: [-1]        # elbow = sign(sin q2); -1: elbow above the shoulder-wrist line (x > 0)
  home_q: [1.210020204355671, -1.89883562521666]   # wrist at (0.45, 0.12) m, elbow -1
  singularity_margin: 0.2   # min |sin q2| (elbow stretched at the reach boundary, or folded)
  tool_length: 0.10         # m. ASSUMPTION: gripper + object of the closed phase (not in the paper)
  joint_limits:             # rad. ASSUMPTION: software limits keeping the elbow in mode -1
    lower: [-0.5, -2.9]
    upper: [2.8, -0.1]

protection:                 # enforced by the bridge whatever the controller commands (hw_bridge.protection)
  velocity_limit: [4.0, 4.0]      # rad/s. ASSUMPTION: ~4x the trajectory's fastest joint (1.05 rad/s)
  position_margin: [0.05, 0.05]   # rad inside kinematics.joint_limits. ASSUMPTION
  # no singularity_guard: an open chain; the joint limits keep |sin q2| >= 0.1
  brake: damping                  # -brake_damping q_dot + the model's gravity (saturated at effort_limit)
  brake_damping: [30.0, 30.0]     # N*m*s/rad. ASSUMPTION: damping ratio ~0.7 through the 40 Hz filter
  rest_velocity: [0.05, 0.05]     # rad/s on every joint for 20 samples: at rest
  brake_time: 0.5                 # s
  hold: true                      # a vertical arm falls with zero output: the brake holds it until enable / estop

actuators:                  # one entry per motor, in joint order
  - joint: shoulder
    kind: revolute
    encoder_counts_per_rev: 8192   # ASSUMPTION: 2048-line encoder on the motor, quadrature x4
    encoder_sign: 1
    transmission: 100.0      # motor rad per joint rad. ASSUMPTION: 100:1 gearhead
    torque_constant: 0.10    # N*m/A. ASSUMPTION
    amplifier_gain: 1.5      # A/V, current mode. ASSUMPTION (15 A at 10 V)
    peak_current: 15.0       # A. ASSUMPTION -> 150 N*m at the joint
    continuous_current: 7.5  # A. ASSUMPTION
    effort_limit: 60.0       # N*m, software limit (static gravity torque is about 30 N*m)
  - joint: elbow
    kind: revolute
    encoder_counts_per_rev: 8192
    encoder_sign: 1
    transmission: 100.0
    torque_constant: 0.10
    amplifier_gain: 1.5
    peak_current: 15.0
    continuous_current: 7.5
    effort_limit: 30.0       # N*m (static gravity torque up to about 12 N*m)

daq:                        # Sensoray-626-like board, as on the five-bar
  dac_bits: 14
  dac_volts: 10.0
  encoder_bits: 24

signal_processing:
  velocity_filter_hz: 40.0  # ASSUMPTION: backward difference + 1st-order low-pass

simulation:
  substeps: 2
  coulomb_smoothing: 0.005  # rad/s (no effect while the friction coefficients are zero)
  initial_q: [1.210020204355671, -1.89883562521666]

trajectory:                 # a vertical circle in the workspace, entered smoothly from home
  kind: circle
  start: [0.45, 0.12]
  center: [0.45, 0.22]
  radius: 0.10
  omega: 2.0
  kappa: 10.0
  duration: 10.0

controllers:                # pose-space gains. ASSUMPTION: chosen here (the paper runs no controller) so
                            # that the loop stays well below the 40 Hz velocity filter with one sample
                            # of delay; the smallest eigenvalue of Ms is about 1.5 kg.
  pd:                 {kp: [15000, 15000], kv: [250, 250]}   # no gravity compensation: sags ~2.5 mm
  pid:                {kp: [15000, 15000], kv: [250, 250], ki: [150000, 150000], integral_limit: [0.02, 0.02]}
  pd_precompensation: {kp: [15000, 15000], kv: [250, 250]}
  pd_plus:            {kp: [15000, 15000], kv: [250, 250]}
  pd_compensation:    {kp: [15000, 15000], kv: [250, 250]}
  computed_torque:    {kp: [2500, 2500], kv: [100, 100]}     # 1/s^2, 1/s (they multiply Ms)
  adaptive:                 # theta = [a1, a2, b, g1, g2, fv1, fv2, fc1, fc2] (Serial2R.theta_names)
    lambda: [50, 50]
    kd: [300, 300]
    gamma: [0.5, 0.5, 0.5, 50.0, 50.0, 0.1, 0.1, 0.1, 0.1]
    theta0: [1.0, 0.2, 0.4, 25.0, 10.0, 0.0, 0.0, 0.0, 0.0]   # about 80 % of nominal: it must learn
