# trajectory_generator parameters.
trajectory_generator:
  ros__parameters:
    profile: quintic           # linear | cubic | quintic | lspb | min_time
    planner: direct            # direct | cartesian | potential_field | prm
    sample_rate_hz: 100.0      # [Hz]
