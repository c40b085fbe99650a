# Quanser 6-3-PUS Hexapod of chapter 5 (sections 5.1-5.4) of I. Medina López, "Modelado y Control
# de Robots Paralelos en Espacio de Postura", M.Sc. thesis, Tecnológico Nacional de México /
# Instituto Tecnológico de La Laguna, Torreón, 2018 (advisors R. E. Campa Cocom, A. I. Soto
# Marrufo): the thesis (Medina López 2018).
# The thesis gives the geometry (5.4.2), the home configuration (5.84) and the motor
# figures (0.530 N*m continuous <-> 333.01 N).  Its masses and inertias come from a
# reference [24] that is not available, so every inertial, friction, encoder and
# amplifier value below is an ESTIMATE marked ASSUMPTION: replace it with the
# manufacturer's data before trusting a hardware run.  See docs/HEXAPOD_MODEL.md.
robot: hexapod

geometry:                   # m, measured on the robot (thesis 5.4.2)
  L_B: 0.866                # side of the base triangle T1-T2-T3 (rail sides)
  L: 0.378                  # leg length, U centre to S centre
  H_PQ: 0.091               # height of the P-triangle (S centres) below the platform surface
  L_P: 0.433                # side of the P-triangle = L_B / 2 (thesis 5.1)
  # the rail frames are Rz(beta_i), beta = (270, 30, 150) deg, fixed by the construction

inertia:                    # kg, m, kg*m^2. ALL ASSUMPTION (estimates from the geometry)
  # platform: 10 mm aluminium triangle of side 0.50 m (2.92 kg, 5 mm below F) plus three
  # S-joint brackets of 0.25 kg at radius L_P/sqrt(3), half-way down to the P-triangle
  # (the thesis's "two links of each S joint" are lumped here)
  platform_mass: 3.67
  platform_com_below_F: 0.0133   # CoM on the Z_F axis, this far below the surface point F
  platform_I_transverse: 0.055   # about an axis through the CoM parallel to X_F (= Y_F, threefold symmetry)
  platform_I_axial: 0.108        # about Z_F
  # leg: steel rod 12 mm x 0.378 m (0.336 kg) + upper U yoke 0.06 kg at D + ball end 0.05 kg at P
  leg_mass: 0.446
  leg_com_from_U: 0.185          # along the leg from the U-joint centre D_j
  leg_I_transverse: 0.0079       # about the CoM, perpendicular to the leg
  leg_I_axial: 1.6e-5
  # carriage (the P-U link) with the lower U yoke and linear bearing
  carriage_mass: 0.35
  ucross_mass: 0.04              # U-joint cross: translates with the carriage ...
  ucross_I_axis: 1.0e-5          # ... and turns by phi_i about the rail axis
  rotor_inertia: 3.0e-5          # motor rotor + coupling + lead screw, reflected as J (2 pi / lead)^2 = 11.8 kg
  gravity: 9.81

model:                      # per rail, ASSUMPTION: lead screw + linear guide friction
  fv_pos: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0]   # N*s/m, positive velocity
  fv_neg: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0]   # negative velocity
  fc_pos: [8.0, 8.0, 8.0, 8.0, 8.0, 8.0]         # N (about 0.013 N*m at the motor)
  fc_neg: [8.0, 8.0, 8.0, 8.0, 8.0, 8.0]
  dk_tolerance: 1.0e-13     # m of side-length error, Newton-Raphson direct kinematics
  dk_max_iterations: 30

kinematics:
  home_q: [0.1765, 0.1765, 0.1765, 0.1765, 0.1765, 0.1765]   # thesis 5.84: phi = 90 deg, r_F = (0, 0, 0.42526)
  singularity_margin: 0.1   # smallest cos(mu), 1/cond(J_A), 1/cond(d gamma/d phi) for trajectories
  joint_limits:             # m, rail travel. ASSUMPTION: 30 mm clearance at B_i, 33 mm before the vertex T
    lower: [0.03, 0.03, 0.03, 0.03, 0.03, 0.03]
    upper: [0.40, 0.40, 0.40, 0.40, 0.40, 0.40]

protection:                 # enforced by the bridge whatever the controller commands (hw_bridge.protection)
  velocity_limit: [0.3, 0.3, 0.3, 0.3, 0.3, 0.3]        # m/s. ASSUMPTION: 1800 rpm on the 10 mm lead, 6.5x the thesis trajectory's fastest rail
  position_margin: [0.005, 0.005, 0.005, 0.005, 0.005, 0.005]   # m inside kinematics.joint_limits. ASSUMPTION
  singularity_guard: 0.05   # smallest cos_mu, inv_cond_JA, inv_cond_Dphi at the predicted stop (half the trajectory margin). ASSUMPTION
  brake: damping            # -brake_damping q_dot + the model's gravity (saturated at effort_limit)
  brake_damping: [2000, 2000, 2000, 2000, 2000, 2000]   # N*s/m. ASSUMPTION: damping ratio ~0.7 on the ~13 kg rail inertia, 50 Hz filter
  rest_velocity: [0.005, 0.005, 0.005, 0.005, 0.005, 0.005]   # m/s on every rail for 20 samples: at rest
  brake_time: 0.5           # s: not at rest by then: the fault says so (the brake stays on: hold)
  hold: true                # at rest the brake stays on until enable / estop: with zero output the platform
                            # falls (near the workspace edge gravity loads a rail with up to ~300 N, the
                            # rails' Coulomb friction holds 8 N; the lead screws are back-drivable: ASSUMPTION)

actuators:                  # one entry per rail, in joint order; effort in N
  - &rail
    joint: q0
    kind: prismatic
    encoder_counts_per_rev: 4096   # ASSUMPTION: 1024-line encoder on the motor, quadrature x4 (2.44 um per count)
    encoder_sign: 1
    transmission: 628.3185307179587   # motor rad per m = 2 pi / lead, lead 10 mm (0.530 N*m <-> 333.01 N, thesis 5.4.2)
    torque_constant: 0.106   # N*m/A. ASSUMPTION: 0.530 N*m continuous at 5 A
    amplifier_gain: 1.0      # A/V, current mode. ASSUMPTION (10 V -> peak current)
    peak_current: 10.0       # A. ASSUMPTION (666 N peak)
    continuous_current: 5.0  # A. ASSUMPTION (0.530 N*m, 333 N continuous)
    effort_limit: 333.01     # N, the thesis's maximum continuous force; saturated and counted by the bridge
  - {<<: *rail, joint: q1}
  - {<<: *rail, joint: q2}
  - {<<: *rail, joint: q3}
  - {<<: *rail, joint: q4}
  - {<<: *rail, joint: q5}

daq:                        # Sensoray-626-like board, as on the five-bar
  dac_bits: 14              # bipolar, codes -8192..8191 (0.081 N per code here)
  dac_volts: 10.0
  encoder_bits: 24          # counters wrap modulo 2^24

signal_processing:
  velocity_filter_hz: 50.0  # ASSUMPTION: backward difference + 1st-order low-pass

simulation:
  substeps: 1               # RK4 sub-steps per 1 ms period: 1, 2 and 4 give the same RMS to 6 digits
  coulomb_smoothing: 0.001  # m/s: sign(v) -> tanh(v / 0.001) in the simulated plant only
  initial_q: [0.1765, 0.1765, 0.1765, 0.1765, 0.1765, 0.1765]

motion_limits:              # per pose coordinate, for motions planned at run time (goals, hold: pose_control.replan)
  velocity: [0.02, 0.02, 0.02, 0.05, 0.05, 0.05]        # m/s, rad/s. ASSUMPTION: 1.6x the thesis trajectory
                            # (0.0126 m/s, 0.033 rad/s); all six at once, within 30 mm / 0.1 rad of home, the
                            # fastest rail is 0.29 m/s < protection 0.3
  acceleration: [0.1, 0.1, 0.1, 0.25, 0.25, 0.25]       # m/s^2, rad/s^2. ASSUMPTION: each speed reached in 0.2 s

trajectory:                 # thesis 5.86-5.87: c1 = c2 = c3 = dz = 0.02 m, c4 = c5 = c6 = pi/60 rad,
  kind: ramped_harmonic     # kappa = 0.01 s^-3, omega = 0.2 pi rad/s.  z0 is our home height
  chi0: [0.0, 0.0, 0.42526299525972067, 0.0, 0.0, 0.0]   # 0.42526 (eq. 5.20), not the printed 0.424,
  A: [0.02, 0.0, 0.0, 0.05235987755982988, 0.0, 0.0]  # so that chi_d(0) is the home pose exactly
  B: [0.0, 0.02, 0.02, 0.0, 0.05235987755982988, 0.05235987755982988]
  C: [0.0, 0.0, -0.02, 0.0, 0.0, 0.0]
  omega: 0.6283185307179586
  kappa: 0.01
  duration: 30.0            # the ramp settles by 10 s; two full 10 s periods follow

# Pose-space gains.  The thesis gives none for the Hexapod: chosen for omega_n = 50 rad/s,
# zeta = 1 on each axis (the bandwidth of the thesis's five-bar computed torque, Kp = 2530)
# with the diagonal of Ms at home, Ms = diag(42.2, 42.2, 271.6 kg, 4.86, 8.75, 8.75 kg*m^2):
# Kp = Ms_ii omega_n^2 [N/m | N*m/rad], Kv = 2 zeta omega_n Ms_ii, Ki = Ms_ii omega_n^3 / 5
# (a fifth of the Routh bound Kv Kp / Ms_ii).  The rail friction (8 N Coulomb) is not in
# any model-based law, so the model-based laws track about as well as PD with these gains.
controllers:
  pd:                 {kp: [105000, 105000, 680000, 12000, 22000, 22000], kv: [4200, 4200, 27000, 490, 875, 875]}
  pid:                {kp: [105000, 105000, 680000, 12000, 22000, 22000], kv: [4200, 4200, 27000, 490, 875, 875],
                       ki: [1050000, 1050000, 6800000, 120000, 220000, 220000],
                       integral_limit: [0.002, 0.002, 0.002, 0.01, 0.01, 0.01]}   # m*s, rad*s
  pd_precompensation: {kp: [105000, 105000, 680000, 12000, 22000, 22000], kv: [4200, 4200, 27000, 490, 875, 875]}
  pd_plus:            {kp: [105000, 105000, 680000, 12000, 22000, 22000], kv: [4200, 4200, 27000, 490, 875, 875]}
  pd_compensation:    {kp: [105000, 105000, 680000, 12000, 22000, 22000], kv: [4200, 4200, 27000, 490, 875, 875]}
  computed_torque:    {kp: 2500.0, kv: 100.0}    # 1/s^2, 1/s: omega_n = 50 rad/s, zeta = 1 (eq. 5.81)
  # Slotine-Li (thesis 4.6.5 on the 20 Hexapod parameters, Hexapod.theta): Kd s = Kv e_dot + Kp e
  # with the PD gains above (Kd = Kv, lambda = Kp / Kv = 25 1/s); gamma = theta_nominal^2 [1/s]
  # per parameter (ASSUMPTION: chosen in simulation, estimates move by ~1-4 % over 30 s)
  adaptive:
    lambda: [25, 25, 25, 25, 25, 25]
    kd: [4200, 4200, 27000, 490, 875, 875]
    gamma: [13.47, 0.003025, 0.01166, 0.1989, 6.241e-05, 2.56e-10, 149.7, 1.0e-10,
            625, 625, 625, 625, 625, 625, 64, 64, 64, 64, 64, 64]
