# bilateral_controller parameters.
bilateral_controller:
  ros__parameters:
    rate_hz: 1000.0            # control loop rate [Hz]
    mode: position             # position | rate | trajectory | hold
    scale: 2.0                 # mu: slave motion per unit master motion
    master_timeout_s: 0.05     # hold the slave after this long without master input [s]
