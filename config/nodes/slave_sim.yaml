# slave_sim parameters (ROS params-file format; SI units, angles in rad).
slave_sim:
  ros__parameters:
    rate_hz: 1000.0            # physics step and joint_states rate [Hz]
    realtime_priority: 50      # SCHED_FIFO, last in the loop: steps on time (0: normal)
    realtime_budget: 0.45      # SCHED_DEADLINE for the main thread: 450 us of every 1 ms (0: FIFO like the rest)
    robot: robots/puma560.yaml
    scene: scenes/default.yaml # a wall at x = 0.55 m in front of home (see the file)
    # In the graph bilateral_controller sends g(q) as the effort feed-forward, so the
    # servo must not add it again; holding on a stale command it compensates itself.
    gravity_compensation: false
    command_timeout_s: 0.1     # hold position after this long without a command [s]
    gui: false                 # true opens the PyBullet GUI (needs $DISPLAY)
    # Joint servo: tau = kp (q_d - q) + kd (qdot_d - qdot) + effort_ff + g(q), clipped
    # to the robot config's effort limits. The model has the PUMA's link inertias
    # but no motor (rotor) inertia, so the wrist is very light (joint 6: 4e-5 kg m^2)
    # and its gains are bounded by the 1 ms explicit step.
    kp: [2500.0, 2500.0, 600.0, 40.0, 25.0, 4.0]     # [N m/rad]
    kd: [100.0, 100.0, 20.0, 0.4, 0.2, 0.02]         # [N m s/rad]
    # Joint friction (the real-robot limitation of the course notes): Coulomb level
    # [N m] and viscous coefficient [N m s/rad]. For scale, Corke's PUMA 560 values
    # reflected to the joints are about 25/14/7/0.9/0.7/0.3 N m and 6/9/4/0.4/0.4/0.2
    # N m s/rad, with the motor inertia this model lacks.
    friction: [1.0, 1.0, 0.5, 0.02, 0.02, 0.005]
    damping: [1.0, 1.0, 0.5, 0.01, 0.01, 0.002]
    # Sensors: joint encoders on the published positions (the servo sees the same
    # readings, as on the real arm; velocities are the true ones). The PUMA's
    # motor encoders through its gears give about 1e-4 rad per count at the joints.
    encoder_resolution: 1.0e-4 # [rad], 0 = ideal
    position_noise_std: 0.0    # [rad] Gaussian noise before quantisation
    # home_q (start-up and ~/reset) [rad]: by default each joint's `home` in
    # config/robots/puma560.yaml ([0, -55, 50, 0, -75, 0] deg); set it here to override.
    wrench_divisor: 1          # slave/wrench every Nth step (1: 1 kHz, DESIGN.md; force reflection wants 1)
