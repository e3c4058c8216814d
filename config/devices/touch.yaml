# Master device: a Geomagic Touch class haptic arm (docs/design.md, "The robots").
# SI units throughout (m, rad, s, kg, N, N m, A, V, ohm, H); degrees only in comments.
# Read by robo_teleop.config.device.load_device_config -> core.haptic_device.TouchParameters.
#
# Kinematics (see core/haptic_device.py): base yaw, shoulder pitch, elbow pitch
# (actuated: motor encoder -> capstan -> joint), then a gimbal yaw/pitch/roll
# (passive: potentiometers). The handle point is the gimbal centre.
# Home = the arms orthogonal (the Touch's nominal position) = workspace centre,
# handle at (0.188, 0.000, 0.130) m in master_base. The joint limits are the
# ranges a 70 (x) x 160 (y) x 120 (z) mm box around home needs, plus ~2 deg,
# so the reachable workspace is that box (test/core/device/test_haptic_device.py).

rate_hz: 1000.0              # device servo and publishing rate [Hz]
velocity_cutoff_hz: 20.0     # low-pass on joint velocities, as the Touch driver [Hz]
peak_force: 3.3              # largest handle force the driver commands [N]
max_stiffness: 400.0         # stiffest virtual spring rendered stably at rate_hz [N/m]
max_damping: 4.0             # most virtual damping rendered stably at rate_hz [N s/m]
# The two maxima are CHAI3D's device table for a Touch-class device; the haptic
# renderer and the fixture files refuse anything above them.
# What the motors can make (1 A, 0.24 N m per joint): at home 2.6 N along x,
# 1.26 N along y, 1.3 N along z, 4.3 N in the strongest direction; at least
# 1.0 N in every direction anywhere in the workspace. Beyond that the driver
# scales all three currents together, so the force keeps its direction.

geometry:
  shoulder_height: 0.130     # base plate (master_base origin) to shoulder axis [m]
  upper_arm: 0.133           # shoulder axis to elbow axis [m]
  forearm: 0.133             # elbow axis to gimbal centre (handle point) [m]
  home: [0.0, 0.785398, -1.570796]   # actuated joints at home: 0, 45, -90 deg [rad]

joint_limits:                # [lower, upper] per joint [rad]
  - [-0.523599, 0.523599]    # 1 base yaw       +-30 deg
  - [0.122173, 1.308997]     # 2 shoulder       7 .. 75 deg
  - [-1.954769, -0.767945]   # 3 elbow          -112 .. -44 deg (relative to the upper arm)
  - [-2.4, 2.4]              # 4 gimbal yaw     +-137.5 deg
  - [-1.2, 1.2]              # 5 gimbal pitch   +-68.8 deg (singular at +-90)
  - [-2.6, 2.6]              # 6 gimbal roll    +-149 deg

encoder:                     # on each motor shaft, before the capstan
  cycles_per_rev: 500        # optical disc cycles per motor revolution (4x: 2000 counts/rev)
  counter_bits: 16           # hardware counter register width (wraps at 65536)
  # joint resolution 2 pi / (2000 N) = 0.25 mrad -> about 0.05 mm at the handle

transmission:                # capstan drives: theta_joint r_drum = theta_motor r_capstan
  capstan_radius: [0.0045, 0.0045, 0.0045]   # on the motor shaft [m]
  drum_radius: [0.055, 0.057, 0.057]         # on the joint [m] -> N = 12.2, 12.7, 12.7
  efficiency: 0.97                           # torque efficiency, motor -> joint
  motor_direction: [1, -1, 1]                # motor angle = direction * N * joint angle

motor:                       # DC brush motor, one type on all three joints
  resistance: 5.0            # armature resistance R [ohm]
  inductance: 4.0e-4         # armature inductance L [H] (L/R = 80 us)
  k_t: 0.020                 # torque constant [N m/A]
  k_v: 0.020                 # back-emf constant [V s/rad] (= k_t in SI)

amplifier:                   # current drive: i_cmd = V_cmd / R_sense, saturated
  r_sense: 2.0               # command volts per ampere [ohm]
  current_limit: 1.0         # [A] -> 0.25 N m per joint after the capstan
  supply_voltage: 12.0       # output stage supply [V]
  loop_gain: 100.0           # inner current loop gain [V/A]

potentiometer:               # on the gimbal joints 4, 5, 6
  angle_range:               # electrical travel [rad] (300 deg), joint 4, 5, 6
    - [-2.618, 2.618]
    - [-2.618, 2.618]
    - [-2.618, 2.618]
  v_in: 5.0                  # track supply [V]
  v_ref: 5.0                 # ADC reference [V]
  adc_bits: 12               # -> 1.28 mrad per code
  noise_std: 0.001           # Gaussian noise on the wiper voltage [V] (0.8 codes)

dynamics:                    # counterbalanced: no gravity
  joint_inertia: [4.0e-4, 4.0e-4, 2.5e-4, 1.0e-5, 1.0e-5, 5.0e-6]   # incl. N^2 J_rotor [kg m^2]
  handle_mass: 0.020                                               # at the handle point [kg]
  viscous_friction: [2.0e-3, 2.0e-3, 1.0e-3, 2.0e-5, 2.0e-5, 1.0e-5]  # [N m s/rad]
  coulomb_friction: [6.0e-3, 6.0e-3, 4.0e-3, 5.0e-5, 5.0e-5, 2.0e-5]  # [N m] (~0.04 N at the handle)
  stop_stiffness: 200.0      # joint stops beyond the limits [N m/rad]
  stop_damping: 0.5          # [N m s/rad]
