# bilateral_controller parameters (SI units; ranges are declared in the node).
bilateral_controller:
  ros__parameters:
    rate_hz: 1000.0            # control loop rate [Hz]
    realtime_priority: 55      # SCHED_FIFO, after the master, ahead of the slave (0: normal)
    realtime_budget: 0.65      # SCHED_DEADLINE for the main thread: 650 us of every 1 ms (0: FIFO like the rest)
    mode: position             # position | rate | trajectory | hold
    scale: 2.0                 # mu: slave motion per unit master motion
    feedback: bilateral_pd     # bilateral_pd | force_reflection | none
    kp_force: 150.0            # bilateral PD stiffness on the master [N/m]
    kd_force: 2.0              # bilateral PD damping [N s/m]
    reflection_gain: 0.1       # master N per slave contact N (force_reflection)
    force_limit: 3.3           # master force saturation [N] (the device's peak)
    rate_gamma: 4.0            # rate mode: slave [m/s] per master [m]
    rate_deadband: 0.005       # rate mode deadband [m]
    centering_k: 100.0         # rate mode centering spring [N/m]
    master_timeout_s: 0.05     # hold after this long without master input [s]
    joint_margin: 0.1          # keep commands inside the joint limits by [rad]
    velocity_scale: 0.5        # fraction of the joint velocity limits allowed
    condition_slow: 17.0       # Jacobian condition number where motion slows
    condition_stop: 30.0       # ... and where motion towards the singularity stops
    orientation_rate: 3.0      # fastest turn of the tool target [rad/s]
    following_error_limit: 0.05  # the most the command leads a measured joint [rad]
    workspace_lower: [-0.9, -0.9, -0.4]   # workspace box of the tool target [m]
    workspace_upper: [0.9, 0.9, 1.1]
    gravity_feedforward: true  # g(q) in the command's effort (slave_sim compensation off)
    clutch_button: 0           # index of the clutch in /master/buttons
    robot: robots/puma560.yaml
