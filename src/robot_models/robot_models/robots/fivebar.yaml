# Five-bar parallel robot of chapter 4 (Tables 4.1-4.3) of I. Medina López, "Modelado y Control de
# Robots Paralelos en Espacio de Postura", M.Sc. thesis, Tecnológico Nacional de México / Instituto
# Tecnológico de La Laguna, Torreón, 2018 (advisors R. E. Campa Cocom, A. I. Soto Marrufo): the
# thesis (Medina López 2018).
# Every value that the thesis does not give is marked ASSUMPTION: replace it with the
# prototype's data sheet value before trusting a hardware run.
robot: fivebar

model:                      # thesis Table 4.1 (m, kg, kg*m^2) and Table 4.2 (friction)
  l0: 0.127                 # HALF the base length A1A2 (A1A2 = 2 l = 0.254 m)
  l1: 0.127
  l2: 0.127
  l3: 0.127
  l4: 0.127
  lc1: 0.047
  lc2: 0.069
  lc3: 0.045
  lc4: 0.062
  m1: 0.12600
  m2: 0.08535
  m3: 0.12100
  m4: 0.06300
  I1: 0.00170
  I2: 0.00001
  I3: 0.00140
  I4: 0.00001
  fv_pos: [0.010100, 0.004518]   # N*m*s/rad, motor 1, motor 2, positive velocity
  fv_neg: [0.010330, 0.004730]   # negative velocity
  fc_pos: [0.028130, 0.030300]   # N*m
  fc_neg: [0.032860, 0.033100]

kinematics:
  working_mode: [-1, -1]    # eps of eqs. 4.9-4.10; home q = (0, 90 deg) has eps = (-1, -1)
  assembly_mode: 1          # P left of B1->B2 (home)
  home_q: [0.0, 1.5707963267948966]
  singularity_margin: 0.2   # min |sin beta_i| and |sin(theta2 - theta1)| for trajectories
  singularity_stop: 0.05    # below this the controllers refuse to compute (zero output)
  joint_limits:             # rad. ASSUMPTION: software limits around the thesis workspace
    lower: [-1.2, 0.4]      # (the trajectory of 4.7 spans q1 in [-0.27, 0.49], q2 in [0.91, 1.57])
    upper: [1.6, 3.0]

protection:                 # enforced by the bridge whatever the controller commands (hw_bridge.protection)
  velocity_limit: [4.0, 4.0]      # rad/s. ASSUMPTION: 7.5x the thesis trajectory's fastest joint (0.53 rad/s)
  position_margin: [0.02, 0.02]   # rad: the predicted stop stays this far inside kinematics.joint_limits. ASSUMPTION
  singularity_guard: 0.05         # smallest |sin beta_i|, |sin(theta2 - theta1)| at the predicted stop. ASSUMPTION (= singularity_stop)
  brake: damping                  # -brake_damping q_dot (+ gravity: none in this horizontal plane), saturated; zero: zero output at once
  brake_damping: [0.5, 0.5]       # N*m*s/rad. ASSUMPTION: damping ratio ~0.5 through the 40 Hz velocity filter
  rest_velocity: [0.2, 0.2]       # rad/s on every joint for 20 samples: at rest, the brake ends (zero, e-stop latched)
  brake_time: 0.5                 # s: the brake ends after this long at the latest
  hold: false                     # at rest: zero output and the DAQ's e-stop (nothing pulls the links)

actuators:                  # one entry per active joint, in joint order
  - joint: q1
    kind: revolute
    encoder_counts_per_rev: 8192   # ASSUMPTION: 2048-line encoder on the motor, quadrature x4
    encoder_sign: 1
    transmission: 1.0        # motor rad per joint rad. ASSUMPTION: direct drive
    torque_constant: 0.10    # N*m/A. ASSUMPTION
    amplifier_gain: 1.5      # A/V, current mode. ASSUMPTION (BE15A8 at full scale: 15 A at 10 V)
    peak_current: 15.0       # A, BE15A8 data sheet
    continuous_current: 7.5  # A, BE15A8 data sheet
    effort_limit: 1.0        # N*m, software limit applied by the bridge (saturated and counted)
  - joint: q2
    kind: revolute
    encoder_counts_per_rev: 8192
    encoder_sign: 1
    transmission: 1.0
    torque_constant: 0.10
    amplifier_gain: 1.5
    peak_current: 15.0
    continuous_current: 7.5
    effort_limit: 1.0

daq:                        # Sensoray-626-like board (thesis appendix A)
  dac_bits: 14              # bipolar, codes -8192..8191
  dac_volts: 10.0           # full scale +-10 V
  encoder_bits: 24          # counters wrap modulo 2^24

signal_processing:
  velocity_filter_hz: 40.0  # ASSUMPTION: backward difference + 1st-order low-pass

simulation:
  substeps: 2               # RK4 sub-steps per 1 ms control period
  coulomb_smoothing: 0.005  # rad/s: sign(v) -> tanh(v / 0.005) in the simulated plant only
  initial_q: [0.0, 1.5707963267948966]

motion_limits:              # per pose coordinate, for motions planned at run time (goals, hold: pose_control.replan)
  velocity: [0.1, 0.1]      # m/s. ASSUMPTION: 2.5x the thesis circle (0.04 m/s); at 0.1 m/s in any direction,
                            # anywhere singularity_margin allows, no joint exceeds 3.59 rad/s < protection 4.0
  acceleration: [0.5, 0.5]  # m/s^2. ASSUMPTION: a 0.1 m/s stop in 0.2 s; well under the 1 N*m effort limit

trajectory:                 # thesis 4.7: smooth start into a circle, period 2 pi s, 19 s
  kind: circle
  start: [0.0, 0.127]
  center: [0.04, 0.127]
  radius: 0.04
  omega: 1.0
  kappa: 10.0
  duration: 19.0

controllers:                # pose-space gains; Table 4.3 unless marked
  pd:                 {kp: [506, 506], kv: [13, 13]}
  pid:                {kp: [525, 525], kv: [13, 13], ki: [13, 13], integral_limit: [0.02, 0.02]}
  pd_precompensation: {kp: [536, 536], kv: [13, 13]}
  pd_plus:            {kp: [536, 536], kv: [13, 13]}     # not in Table 4.3: ASSUMPTION, as PD+precomp.
  pd_compensation:    {kp: [536, 536], kv: [13, 13]}     # not in Table 4.3: ASSUMPTION
  computed_torque:    {kp: [2530, 2530], kv: [73, 73]}
  adaptive:
    lambda: [70, 70]
    kd: [5, 5]
    gamma: [5.0e-4, 5.0e-4, 5.0e-4, 5.0e-4, 5.0e-4, 5.0e-4, 2.0e-2, 2.0e-2, 5.0e-3, 5.0e-3]  # 1e-4 A
    # the estimate is projected onto [0, 3 x nominal]: unbounded, it drifted in realtime-like
    # runs (quantisation, one sample of delay) from 1x to 4.5x in 100 s and then diverged
    # (error 8-27 mm, saturated efforts, 6.5 rad/s); with the box a 600 s run keeps < 0.8 mm
    # and the experiment's figures are unchanged (docs/MODEL.md, "Long runs of the adaptive law")
    theta_max: [0.011314, 0.0087400, 0.0012491, 0.00075651, 0.0022438, 0.0014882, 0.0303, 0.013554, 0.08439, 0.0909]
    coulomb_smoothing: 0.0   # sign() as in the thesis
