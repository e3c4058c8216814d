# master_device: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
# Start with: master_device --ros-args --params-file config/nodes/master_device.yaml
master_device:
  ros__parameters:
    realtime_priority: 60      # SCHED_FIFO, first in the loop: each sample on time (0: normal)
    realtime_budget: 0.5       # SCHED_DEADLINE main thread: 500 us of every 1 ms (0: FIFO)
