# Tognon et al., Section VI with Table I: two robots carry a 0.9 kg beam on two elastic
# 1 m cables (20 N/m) with the master-slave admittance law (3) and internal force t_L.
# DRAFT (helper F): the lead reconciles these keys with the config schema; the values map
# one to one onto sitl.elastic.ElasticParams and groundstation.admittance.AdmittanceParams.
# SI units, world frame z up.

controller:
  type: admittance                 # Tognon et al. (3), (6)-(8), (19)
  internal_force: 1.5              # t_L, N: > 0 stable desired pose; 0 attitude lost; < 0 turns over (Theorem 3)
  admittance:                      # diagonals of M_Ai, B_Ai, K_Ai; robot 1 = uav1 is the master
    virtual_mass: [[3.0, 3.0, 3.0], [0.5, 0.5, 0.5]]          # kg
    virtual_damping: [[18.0, 18.0, 18.0], [1.3, 1.3, 1.3]]    # N s/m
    virtual_stiffness: [[15.0, 15.0, 15.0], [0.0, 0.0, 0.0]]  # N/m; the slave's must be 0
  transport_time: 10.0             # t_f of (19), s: pi_A blends to a new set-point over this
  tracking: {kp: 16.0, kd: 8.0}    # 1/s^2, 1/s: the PD that makes a vehicle follow its filter
  cable_force: mocap               # mocap: k_i * measured stretch (1); sim: the plant's truth
  model:                           # the system as the law knows it (Table I)
    load_mass: 0.9                 # m_L, kg
    half_length: 0.433             # |^L b_1|, m (^L b_1 = -^L b_2 along the beam's x axis)
    stiffness: [20.0, 20.0]        # k_i, N/m
    rest_lengths: [1.0, 1.0]       # l0_i, m
    robot_masses: [1.02, 0.993]    # m_Ri, kg

mission:                           # the desired load pose of Table I
  desired_pose:
    position: [0.3, 0.3, 0.2]      # p_L, m
    euler_zyx: [0.0, 0.3926990817, 0.4487989505]   # roll 0, pitch pi/8, yaw pi/7, rad
  # transport run of Section VI: then move to [4.5, 4.5, 5.0]

system:
  gravity: 9.81
  attitude_gain: 10.0              # k_theta of P&D (36), 1/s (attitude_loop robots only)

sim:
  plant: elastic
  step: 0.01                       # s: 0.01 airborne; <= 0.002 with ground contact
  elastic:
    robot_model: double_integrator # double_integrator (the paper's (2)) | attitude_loop (our vehicles)
    load_mass: 0.9                 # m_L, kg
    load_inertia: [0.112, 5.681, 5.681]   # J_L diagonal, kg m^2 (Table I)
    load_damping: [0.1, 2.0, 2.0]  # B_L diagonal, N m s: not in Table I (errata); sets settling speed only
    attachments: [[0.433, 0.0, 0.0], [-0.433, 0.0, 0.0]]   # ^L b_i, m
    stiffness: [20.0, 20.0]        # k_i, N/m
    rest_lengths: [1.0, 1.0]       # l0_i, m
    cable_damping: [0.0, 0.0]      # N s/m, only while taut (0 = the paper's model)
    robot_masses: [1.02, 0.993]    # m_Ri, kg
    robot_drag: 0.0                # N s/m
    ground: false                  # true: floor contact at z = 0 (take-off / landing)
    ground_stiffness: 10000.0      # N/m per contact point
    ground_damping: 200.0          # N s/m per contact point
    friction: 0.5                  # Coulomb coefficient
    friction_speed: 0.01           # m/s, regularisation
    vehicle_rest_height: 0.1       # m, p_Ri when landed
    load_rest_height: 0.0          # m, B_i when the beam lies on the floor
