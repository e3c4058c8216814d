# master_device parameters (units in the names or comments; SI).
# Start with: master_device --ros-args --params-file config/nodes/master_device.yaml
master_device:
  ros__parameters:
    rate_hz: 1000.0            # device loop and publishing rate [Hz]
    realtime_priority: 60      # SCHED_FIFO, first in the loop: each sample on time (0: normal)
    realtime_budget: 0.5       # SCHED_DEADLINE for the main thread: 500 us of every 1 ms (0: FIFO like the rest)
    device: devices/touch.yaml # device data table, relative to config/
    operator: scripted         # scripted | replay | keyboard | joy
    session: sessions/default.yaml   # operator scripted: session file, relative to config/
    loop_session: false        # repeat the session (or replay); false: hold at the last point
    force_timeout_s: 0.1       # zero the force after this long without a command [s]
    max_force_n: 100.0         # force commands above this are absurd: rejected, force zeroed [N]
    buttons_rate_hz: 20.0      # master/buttons on every change and at least this often [Hz]
    replay_bag: ''             # operator replay: recorded bag folder (or .mcap file)
    replay_topic: /master/pose # operator replay: the pose topic in that bag
    keyboard_step: 0.002       # operator keyboard: target step per key press [m]
    keyboard_speed: 0.05       # operator keyboard: speed the target slides at [m/s]
    joy_topic: joy             # operator joy: sensor_msgs/Joy topic
    joy_deadzone: 0.05         # operator joy: stick deadzone, ROS joy convention
    joy_enable_button: 4       # operator joy: dead-man button index (-1: none needed)
    joy_axes: [1, 0, 4]        # operator joy: Joy.axes indices driving x, y, z
    joy_buttons: [5, 0, 1]     # operator joy: Joy.buttons of the clutch, button_1, button_2
    joy_speed: 0.05            # operator joy: target speed at full stick deflection [m/s]
    sim_max_step_s: 0.002      # longest integration step of the simulated device [s]
    seed: -1                   # simulated sensor noise seed (-1: fresh each run)
    aux_divisor: 1             # master/twist and master/joint_states every Nth cycle (1: 1 kHz, DESIGN.md)
    wait_for_subscribers: 0    # the operator starts once master/pose has this many subscribers (0: at once; launch sets it)
    wait_timeout_s: 30.0       # ... or after this long anyway, with a warning [s]
