# Real-time scheduling for the loop and the recorder: opt-in, what the launch's
# --realtime on adds to every node (--params-file config/realtime.yaml), and
# ros2 run users may too. The budgets sum to 1.8 CPUs: on fewer than 4 cores that
# leaves the user less than a core, so the launch's --realtime auto asks for them
# only from 4 cores (docs/configuration.md, "Real-time").
master_device:
  ros__parameters:
    realtime_priority: 60      # SCHED_FIFO, first in the loop: each sample on time
    realtime_budget: 0.5       # SCHED_DEADLINE main thread: 500 us of every 1 ms
bilateral_controller:
  ros__parameters:
    realtime_priority: 55      # after the master, ahead of the slave
    realtime_budget: 0.65
slave_sim:
  ros__parameters:
    realtime_priority: 50      # last in the loop: steps on time
    realtime_budget: 0.45
recorder:
  ros__parameters:
    # Above the loop: what the bag misses is lost for good, and the loop gets the rest.
    realtime_priority: 65
    realtime_budget: 0.2
