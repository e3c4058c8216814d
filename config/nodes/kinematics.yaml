# kinematics parameters.
kinematics:
  ros__parameters:
    robot: robots/puma560.yaml
    ik_branch: closest         # closest | all
    marker_rate_hz: 30.0       # [Hz]
    singularity_tol: 0.05      # flag a singularity when its measure is below this
