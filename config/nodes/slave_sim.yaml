# slave_sim parameters.
slave_sim:
  ros__parameters:
    rate_hz: 1000.0            # physics step and joint_states rate [Hz]
    robot: robots/puma560.yaml
    scene: scenes/default.yaml
    gravity_compensation: true
    command_timeout_s: 0.1     # hold position after this long without a command [s]
    gui: false
