# bilateral_controller: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
bilateral_controller:
  ros__parameters:
    realtime_priority: 55      # SCHED_FIFO, after the master, ahead of the slave (0: normal)
    realtime_budget: 0.65      # SCHED_DEADLINE main thread: 650 us of every 1 ms (0: FIFO)
