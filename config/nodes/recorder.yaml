# recorder parameters (all read-only: fixed for a run). The launch script sets `output` from --out.
recorder:
  ros__parameters:
    output: ''                 # bag folder (rosbag2 layout); empty: do not record, just count
    topics: [all]              # 'all': every topic with a publisher, polled; or a list of names
    exclude_regex: ''          # e.g. '/visualization/.*' to leave markers out
    compression: none          # MCAP chunk compression: none (rosbag2's default), lz4, zstd
    chunk_size: 786432         # bytes per MCAP chunk (rosbag2's default); a SIGKILL loses at most one
    queue_depth: 1000          # keep-last depth of each subscription: 1 s of a 1 kHz topic
    discovery_period: 0.5      # s between looks at the graph (and flushes of completed chunks)
    drain_period: 0.01         # s between takes of every queue into the bag (well under queue_depth's 1 s)
    realtime_priority: 65      # SCHED_FIFO above the loop: a bag's loss is for good, the loop's share is the rest (0: normal)
    realtime_budget: 0.2       # SCHED_DEADLINE for the main thread: 200 us of every 1 ms; the four budgets fill 2 cores' 1.8 (0: FIFO)
