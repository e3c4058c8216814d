# PUMA 560 slave arm (docs/design.md, "The robots"): standard Denavit-Hartenberg,
# theta_i = q_i + theta_offset_i, A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha).
# Kinematics: Corke's standard-DH PUMA 560 without his 0.672 m pedestal;
# d6 = 0.1 m is the tool length, so DH frame 6 is the tool frame slave_ee.
# Link inertial data: Corke's puma560 table (after Armstrong, Khatib and
# Burdick 1986): centre of mass `com` and inertia about it in the axes of DH
# frame i (link i moves with frame i). Joint 1's mass is 0 in that table
# (its rotor and column inertia appear as Iyy = 0.35 about the vertical axis).
# Two changes make every tensor physically consistent (triangle inequality
# Ixx + Iyy >= Izz etc., which PyBullet enforces by zeroing bad tensors):
# link 1 Ixx = Izz = 0.18 (Corke: 0), link 3 Izz = 0.0216 (Corke: 0.0125).
# Effort limits: peak joint torques commonly quoted for the PUMA 560;
# velocity limits: approximate, manufacturer-class joint speeds.
# Home (slave_sim's start and reset, trajectory_generator's ~/home): the tool
# well inside the workspace in front of the robot, elbow bent, wrist away from
# its singularity (q5 = -75 deg); slave_ee at about (0.404, -0.150, 0.092) m.
name: puma560
units:
  length: m
  angle: deg                # dh.alpha, dh.theta_offset, limits.lower/upper, home, base/tool rpy
  angular_velocity: deg/s   # limits.velocity of revolute joints
  mass: kg
  inertia: kg m^2           # [Ixx, Iyy, Izz, Ixy, Iyz, Ixz] about the centre of mass
  torque: N m               # limits.effort of revolute joints
joints:
  - name: joint_1
    type: revolute
    home: 0.0
    dh: {a: 0.0, d: 0.0, alpha: 90.0, theta_offset: 0.0}
    limits: {lower: -160.0, upper: 160.0, velocity: 115.0, effort: 97.6}
    link: {mass: 0.0, com: [0.0, 0.0, 0.0], inertia: [0.18, 0.35, 0.18, 0.0, 0.0, 0.0]}
  - name: joint_2
    type: revolute
    home: -55.0
    dh: {a: 0.4318, d: 0.0, alpha: 0.0, theta_offset: 0.0}
    limits: {lower: -110.0, upper: 110.0, velocity: 110.0, effort: 186.4}
    link: {mass: 17.4, com: [-0.3638, 0.006, 0.2275], inertia: [0.13, 0.524, 0.539, 0.0, 0.0, 0.0]}
  - name: joint_3
    type: revolute
    home: 50.0
    dh: {a: 0.0203, d: 0.15005, alpha: -90.0, theta_offset: 0.0}
    limits: {lower: -135.0, upper: 135.0, velocity: 150.0, effort: 89.4}
    link: {mass: 4.8, com: [-0.0203, -0.0141, 0.070], inertia: [0.066, 0.086, 0.0216, 0.0, 0.0, 0.0]}
  - name: joint_4
    type: revolute
    home: 0.0
    dh: {a: 0.0, d: 0.4318, alpha: 90.0, theta_offset: 0.0}
    limits: {lower: -266.0, upper: 266.0, velocity: 250.0, effort: 24.2}
    link: {mass: 0.82, com: [0.0, 0.019, 0.0], inertia: [1.8e-3, 1.3e-3, 1.8e-3, 0.0, 0.0, 0.0]}
  - name: joint_5
    type: revolute
    home: -75.0
    dh: {a: 0.0, d: 0.0, alpha: -90.0, theta_offset: 0.0}
    limits: {lower: -100.0, upper: 100.0, velocity: 220.0, effort: 20.1}
    link: {mass: 0.34, com: [0.0, 0.0, 0.0], inertia: [0.3e-3, 0.4e-3, 0.3e-3, 0.0, 0.0, 0.0]}
  - name: joint_6
    type: revolute
    home: 0.0
    dh: {a: 0.0, d: 0.1, alpha: 0.0, theta_offset: 0.0}
    limits: {lower: -266.0, upper: 266.0, velocity: 240.0, effort: 21.3}
    # Corke's com z = 0.032 m is from the flange; this frame 6 sits 0.1 m further out.
    link: {mass: 0.09, com: [0.0, 0.0, -0.068], inertia: [0.15e-3, 0.15e-3, 0.04e-3, 0.0, 0.0, 0.0]}
# Pose of DH frame 0 in slave_base, and of the tool frame in DH frame 6.
base: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
tool: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
# Collision model (trajectory_generator's planner, the controller's trajectory check): a
# capsule of radius link_radii[i] along each link i+1, DH frame i to frame i+1 [m]: the
# simulator's 0.04 m cylinders with room to spare.
collision: {link_radii: [0.06, 0.05, 0.05, 0.045, 0.045, 0.025]}
