# trajectory_generator parameters (robo_teleop/nodes/trajectory_generator.py).
# Goals: /trajectory/goal (sensor_msgs/JointState) and /trajectory/goal_pose
# (geometry_msgs/PoseStamped: a topic has one type, so poses have their own).
trajectory_generator:
  ros__parameters:
    profile: quintic           # linear | cubic | quintic | lspb | min_time
    planner: direct            # direct | cartesian | potential_field | prm
    sample_rate_hz: 100.0      # trajectory points [Hz]
    robot: robots/puma560.yaml
    scene: scenes/default.yaml # obstacles for potential_field / prm / collision checks
    # Limits: v_max_scale x the robot's joint velocity limits, a_max_scale x a_max.
    v_max_scale: 0.5
    a_max: [3.0, 3.0, 3.0, 6.0, 6.0, 6.0]   # [rad/s^2] (the robot file has none)
    a_max_scale: 1.0
    duration_s: 0.0            # 0: as fast as the limits allow [s]
    lspb_speed: 0.0            # with lspb and duration_s > 0: cruise speed [rad/s; m/s on lines]
    # home_q [rad]: by default the robot table's home (config/robots/puma560.yaml), as slave_sim's
    joint_state_timeout_s: 1.0 # refuse goals when /slave/joint_states is older [s]
    # Cartesian lines (planner cartesian, ~/plan).
    cartesian_v_max: 0.1       # [m/s]
    cartesian_a_max: 0.5       # [m/s^2]
    cartesian_w_max: 0.5       # [rad/s]
    cartesian_dw_max: 2.0      # [rad/s^2]
    cartesian_step_m: 0.005    # pose spacing of ~/plan paths [m]
    singularity_tol: 0.02      # refuse lines whose shoulder/elbow/wrist measure drops below
    # Collision model: capsules along the DH frames.
    check_collisions: true
    link_radii: [0.06, 0.05, 0.05, 0.045, 0.045, 0.025]   # [m]
    clearance_margin: 0.01     # on top of the certified margin of check_resolution [m]
    check_resolution: 0.02     # joint step between checks [rad]
    # PRM budget.
    prm_samples: 200           # per batch
    prm_max_samples: 2000      # in all
    prm_neighbours: 10
    prm_seed: 0
    prm_shortcut_iterations: 50
    # Potential field (Spong): steps, wells, budget.
    pf_step: 0.01              # alpha [rad]
    pf_attractive: combined    # parabolic | conic | combined
    pf_zeta: 1.0
    pf_d: 0.1                  # [m]
    pf_eta: 1.0e-4
    pf_rho0: 0.15              # [m]
    pf_max_iterations: 3000
    pf_max_random_walks: 10
    pf_seed: 0
