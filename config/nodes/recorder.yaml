# recorder: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
# The launch script sets `output` from --out.
recorder:
  ros__parameters:
    # Above the loop: what the bag misses is lost for good, and the loop gets the rest.
    realtime_priority: 65      # SCHED_FIFO (0: normal)
    realtime_budget: 0.2       # SCHED_DEADLINE main thread: 200 us of every 1 ms (0: FIFO)
