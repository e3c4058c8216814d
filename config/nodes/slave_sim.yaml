# slave_sim: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
slave_sim:
  ros__parameters:
    realtime_priority: 50      # SCHED_FIFO, last in the loop: steps on time (0: normal)
    realtime_budget: 0.45      # SCHED_DEADLINE main thread: 450 us of every 1 ms (0: FIFO)
    # The controller feeds g(q) forward in the command's effort; the drive compensates by
    # itself only while it holds on a stale command.
    gravity_compensation: false
    encoder_resolution: 1.0e-4 # [rad] encoder quantum of the published positions
