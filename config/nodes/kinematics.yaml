# kinematics parameters.
kinematics:
  ros__parameters:
    robot: robots/puma560.yaml
    ik_branch: closest         # closest | all
    marker_rate_hz: 30.0       # [Hz]
