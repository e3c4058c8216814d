# slave_sim: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
slave_sim:
  ros__parameters:
    # The controller feeds g(q) forward in the command's effort; the drive compensates by
    # itself only while it holds on a stale command.
    gravity_compensation: false
    encoder_resolution: 1.0e-4 # [rad] encoder quantum of the published positions
