# Tognon et al., Section VI with Table I: two robots carry a 0.9 kg beam on two elastic
# 1 m cables (20 N/m) with the master-slave admittance law (3) and internal force t_L,
# through the same loop, simulated mocap and force -> RC PWM path as the PID law
# (docs/tognon.md). SI units, world frame z up. uav1 is the master (robot 1, ^L b_1).

mission: missions/tognon_table1.yaml   # the desired pose of Table I, held

system:                            # the system as the law knows it (Table I)
  gravity: 9.81
  vehicle_masses: [1.02, 0.993]    # m_Ri, kg
  cable_lengths: [1.0, 1.0]        # l0_i, m (rest lengths)
  attachments: [0.433, -0.433]     # d_i = ±|^L b_1|, m along the load axis R_L e1
  bar_length: 0.866                # m (drawing)
  bar_inertia: 5.681               # kg m^2, J_L about an axis perpendicular to the beam
  attitude_gain: 10.0              # k_theta of P&D (36), 1/s (attitude-loop vehicles)

controller:
  type: admittance                 # Tognon et al. (3), (6)-(8), (19)
  bar_mass: 0.9                    # m_L the law assumes, kg
  admittance:
    internal_force: 1.5            # t_L, N: > 0 stable desired pose; 0 attitude lost; < 0 turns over
    inertia: [3.0, 0.5]            # M_A1, M_A2 (times I), kg
    damping: [18.0, 1.3]           # B_A1, B_A2 (times I), N s/m
    stiffness: [15.0, 0.0]         # K_A1, K_A2 (times I), N/m; the slave's must be 0
    cable_stiffness: [20.0, 20.0]  # k_i the law assumes, N/m (f_i = k_i * measured stretch)
    transport_time: 10.0           # t_f of (19), s
    tracking_kp: 16.0              # 1/s^2: the PD that makes a vehicle follow its filter
    tracking_kd: 8.0               # 1/s

sim:
  plant: elastic
  step: 0.01                       # s: 0.01 airborne (<= 0.002 is used with ground: true)
  bar_mass: 0.9                    # m_L, kg (truth)
  cable_stiffness: 20.0            # k_i, N/m (truth)
  bar_damping: [0.1, 2.0, 2.0]     # B_L diagonal, N m s: not in Table I (errata); sets settling speed only
  battery: {thrust_loss_per_minute: 0.0}   # the paper has no battery drain
  elastic:
    robot_model: attitude_loop     # attitude_loop (our vehicles, P&D (36)) | double_integrator (no attitude lag)
    load_inertia: [0.112, 5.681, 5.681]    # J_L diagonal, kg m^2 (Table I)
    attachments: [[0.433, 0.0, 0.0], [-0.433, 0.0, 0.0]]   # ^L b_i, m
    rest_lengths: [1.0, 1.0]       # l0_i, m
    ground: false                  # the paper's study is airborne
    initial:                       # Section VI: released at rest off the desired pose
      position: [0.5, 0.1, 0.3]    # p_L, m (0.3 m from the desired position)
      euler_zyx: [0.0, 0.6, 0.85]  # rad: 23 deg more pitch, 23 deg more yaw than desired
      internal_force: 1.5          # N: robots where f̄ of (8) for this pose puts them (7)
      robot_offsets: [[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]]   # m
  mocap: {latency: 0.007, position_noise: 0.0005, angle_noise: 0.002}
  vehicles:                        # the simulated ArduCopters' truth (sitl/model/arducopter_params.py)
    # params: what their firmware has, firmware names and units; unset = the ArduCopter
    # default (a vehicle nobody set up: MOT_THST_HOVER 0.35, ANGLE_MAX 3000 cdeg...). Set here
    # to what `vehicles` above assumes. receiver: null = no RC receiver fitted, or a safety
    # pilot's transmitter sticks {roll, pitch, throttle, yaw} in PWM. thrust_max: null = vehicles[k].
    - params: {MOT_THST_HOVER: 0.5, ANGLE_MAX: 3000, PILOT_Y_RATE: 180.0, ATC_ANGLE_BOOST: 1,
               SYSID_MYGCS: 255, RC1_MIN: 1100, RC1_TRIM: 1500, RC1_MAX: 1900, RC1_DZ: 20,
               RC2_MIN: 1100, RC2_TRIM: 1500, RC2_MAX: 1900, RC2_DZ: 20,
               RC3_MIN: 1100, RC3_TRIM: 1500, RC3_MAX: 1900, RC3_DZ: 30,
               RC4_MIN: 1100, RC4_TRIM: 1500, RC4_MAX: 1900, RC4_DZ: 20}
      receiver: null
      thrust_max: null
    - params: {MOT_THST_HOVER: 0.5, ANGLE_MAX: 3000, PILOT_Y_RATE: 180.0, ATC_ANGLE_BOOST: 1,
               SYSID_MYGCS: 255, RC1_MIN: 1100, RC1_TRIM: 1500, RC1_MAX: 1900, RC1_DZ: 20,
               RC2_MIN: 1100, RC2_TRIM: 1500, RC2_MAX: 1900, RC2_DZ: 20,
               RC3_MIN: 1100, RC3_TRIM: 1500, RC3_MAX: 1900, RC3_DZ: 30,
               RC4_MIN: 1100, RC4_TRIM: 1500, RC4_MAX: 1900, RC4_DZ: 20}
      receiver: null
      thrust_max: null

mocap:
  rate: 100.0                      # Hz, also the law's rate

supervisor:                        # the Table I beam is short; its axis is pitched by pi/8
  max_bar_pitch: 1.2
  geofence_max: [6.0, 6.0, 6.5]    # Section VI's transport (missions/tognon_transport.yaml) goes to (4.5, 4.5, 5) m
