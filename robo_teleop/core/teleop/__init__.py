"""Teleoperation: the bilateral controller, clutch, rate control, force feedback, safety
limits and the joint servo.
"""
from robo_teleop.core.teleop.clutch import (  # noqa: F401
    ClutchedScaling,
)
from robo_teleop.core.teleop.drive import (  # noqa: F401
    FUTURE_TOLERANCE_S,
    Drive,
    DriveSettings,
    commander_reason,
    gain_bound_reason,
    step_towards,
)
from robo_teleop.core.teleop.force_feedback import (  # noqa: F401
    bilateral_pd_force,
    reflected_force,
    saturate_norm,
)
from robo_teleop.core.teleop.joint_servo import (  # noqa: F401
    EncoderModel,
    JointServo,
    pd_feedforward_torque,
    quantize,
    saturate_torque,
)
from robo_teleop.core.teleop.link_model import (  # noqa: F401
    JITTER_SLOPE,
    MIN_TURN_MEAN_S,
    LinkModel,
    gilbert_elliott_transitions,
)
from robo_teleop.core.teleop.rate_control import (  # noqa: F401
    centering_force,
    deadband,
    rate_command,
)
from robo_teleop.core.teleop.safety import (  # noqa: F401
    Watchdog,
    WorkspaceBox,
    clamp_to_limits_with_margin,
    limit_joint_step,
    singularity_speed_scale,
    trajectory_points_reason,
)
from robo_teleop.core.teleop.teleop_controller import (  # noqa: F401
    FEEDBACK,
    MODES,
    StepResult,
    TeleopConfig,
    TeleopController,
)

__all__ = [
    'FUTURE_TOLERANCE_S',
    'MODES',
    'FEEDBACK',
    'StepResult',
    'TeleopConfig',
    'TeleopController',
    'ClutchedScaling',
    'centering_force',
    'deadband',
    'rate_command',
    'bilateral_pd_force',
    'reflected_force',
    'saturate_norm',
    'Watchdog',
    'WorkspaceBox',
    'clamp_to_limits_with_margin',
    'limit_joint_step',
    'singularity_speed_scale',
    'trajectory_points_reason',
    'Drive',
    'DriveSettings',
    'commander_reason',
    'gain_bound_reason',
    'step_towards',
    'EncoderModel',
    'JointServo',
    'pd_feedforward_torque',
    'quantize',
    'saturate_torque',
    'JITTER_SLOPE',
    'MIN_TURN_MEAN_S',
    'LinkModel',
    'gilbert_elliott_transitions',
]
