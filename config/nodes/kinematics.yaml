# kinematics parameters.
kinematics:
  ros__parameters:
    robot: robots/puma560.yaml
    ik_branch: closest         # closest | all
    marker_rate_hz: 30.0       # [Hz]
    singularity_tol: 0.05      # flag a singularity when its measure is below this
    ee_pose_divisor: 1         # slave/ee_pose for every Nth joint state (1: 1 kHz, DESIGN.md)
