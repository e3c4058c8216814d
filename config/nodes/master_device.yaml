# master_device parameters (units in the names or comments; SI).
master_device:
  ros__parameters:
    rate_hz: 1000.0            # device loop and publishing rate [Hz]
    operator: scripted         # scripted | replay | keyboard | joy
    session: sessions/default.yaml
    force_timeout_s: 0.1       # zero the force after this long without a command [s]
