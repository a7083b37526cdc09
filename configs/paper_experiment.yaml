# The experiment of Pereira & Dimarogonas, Section X: two IRIS+ quadrotors carry a 0.33 kg,
# 2 m bar on two 1.4 m cables attached at its ends. SI units, world frame z up.

system:                            # the physical system as the controller knows it
  gravity: 9.81
  vehicle_masses: [1.442, 1.442]   # M, kg (IRIS+)
  cable_lengths: [1.4, 1.4]        # l_i, m
  attachments: [1.0, -1.0]         # d_i, m along n from the bar's centre (its ends)
  bar_length: 2.0                  # m
  bar_inertia: 0.11                # J = m L^2 / 12, kg m^2
  attitude_gain: 6.0               # k_theta of (36), 1/s (the paper does not give it; (41) needs > 1.21)

controller:
  type: pid                        # pid: (10)-(11) + (43); admittance: Tognon et al. (3)
  bar_mass: 0.0                    # kg, the bar mass the law assumes: the paper flew with 0
  gains:
    kp: [2.9, 2.9, 1.0]            # k_p,x k_p,y k_p,z, 1/s^2
    kd: [2.4, 2.4, 1.2]            # k_d,x k_d,y k_d,z, 1/s
    ki_z: 0.5                      # k_i,z, 1/s^3
  saturation:
    p: [1.0, 1.0, 0.5]             # sigma_p, m
    d: [1.0, 1.0, 0.5]             # sigma_d, m/s
    i_z: 5.0                       # sigma_i,z, m/s^2
  integral_init_bar_mass: 0.33     # start the integral where it holds this bar (Theorem 5); null = 0
  windup_fraction: 0.95             # the integral stops at |sigma(k_iz xi)| = 0.95 sigma_iz
  integrand_bound: 0.5             # m, saturates the integrand (a safety net; null = as printed)
  transition: {max_speed: 0.25, max_yaw_rate: 0.3, min_duration: 2.0}

estimator:
  velocity_cutoff_hz: 15.0
  latency_compensation: true
  max_gap: 0.5

vehicles:
  - name: uav1
    sysid: 1
    link: udpout:127.0.0.1:14561   # or a serial device such as /dev/ttyUSB0 (with baud)
    baud: 57600
    rc:
      roll: {channel: 1, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 20}
      pitch: {channel: 2, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 20}
      throttle: {channel: 3, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 30}
      yaw: {channel: 4, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 20}
    angle_max: 0.5236              # ANGLE_MAX, rad (30 deg)
    hover_throttle: 0.5            # MOT_THST_HOVER
    thrust_max: 32.0               # N at full throttle, full battery
    pilot_yaw_rate: 3.1416         # rad/s
  - name: uav2
    sysid: 2
    link: udpout:127.0.0.1:14562
    baud: 57600
    rc:
      roll: {channel: 1, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 20}
      pitch: {channel: 2, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 20}
      throttle: {channel: 3, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 30}
      yaw: {channel: 4, min: 1100, trim: 1500, max: 1900, reversed: false, dead_zone: 20}
    angle_max: 0.5236
    hover_throttle: 0.5
    thrust_max: 32.0
    pilot_yaw_rate: 3.1416

gcs:
  sysid: 255                       # SYSID_MYGCS on the vehicles
  heartbeat_rate: 1.0
  signing_key_file: null           # path to a 32-byte key file; never the key itself

mocap:
  source: sim                      # sim | qualisys | udp | mcap
  rate: 100.0                      # Hz
  bodies: {bar: bar, uav1: uav1, uav2: uav2}   # our name -> the mocap system's body name
  bar_axis: x                      # the bar's body axis along its length (n)
  qualisys: {host: 127.0.0.1, port: 22223}
  udp: {bind: 127.0.0.1, port: 51001, allowed_sources: [127.0.0.1]}

supervisor:
  stale_hold: 0.1                  # T1, s
  stale_land: 1.0                  # T2, s
  heartbeat_timeout: 2.0           # s without a vehicle's HEARTBEAT: it is silent, the pair reacts
  silence_timeout: 0.5             # s without any message from a vehicle: the same
  geofence_min: [-3.0, -3.0, -0.1]
  geofence_max: [3.0, 3.0, 3.5]
  max_tilt: 0.7
  max_cable_angle: 1.0
  max_bar_pitch: 0.6
  min_battery_voltage: 10.5        # V, pre-flight (in flight: each vehicle's BATT_LOW_VOLT, BATT_LOW_TIMER)
  deadline: 0.005

recorder:
  directory: logs
  chunk_size: 1048576              # about 2 s of records: chunks end at each flush_period
  flush_period: 1.0
  scene_rate: 20.0
  truth: true

sim:                               # what the simulator treats as truth
  seed: 1
  plant: rigid                     # rigid (P&D) | elastic (Tognon et al., ground contact)
  step: 0.01                       # s, largest RK4 step (docs/plant.md: 7e-6 m error over 10 s)
  bar_mass: 0.33                   # kg: the real bar, unknown to the law
  headings: [0.0, 0.0]             # rad, the vehicles' held yaw
  battery: {thrust_loss_per_minute: 0.02, voltage_full: 12.6, voltage_empty: 10.5, capacity_minutes: 12.0}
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

mission: missions/paper_experiment.yaml
