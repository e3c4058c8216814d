"""Serial chains from DH tables: forward kinematics, Jacobians, closed-form and numeric
inverse kinematics, gravity and the URDF the simulator loads.
"""
from robo_teleop.core.kinematics.dynamics import (  # noqa: F401
    STANDARD_GRAVITY,
    gravity_torques,
    jacobian_and_gravity,
)
from robo_teleop.core.kinematics.ik import (  # noqa: F401
    BRANCHES,
    IkResult,
    IkSolution,
    ik_batch,
    ik_closest,
    ik_decoupled,
)
from robo_teleop.core.kinematics.ik_numeric import (  # noqa: F401
    ik_dls,
)
from robo_teleop.core.kinematics.jacobian import (  # noqa: F401
    REPRESENTATIONS,
    Singularities,
    analytical_jacobian,
    condition_number,
    condition_number_unchecked,
    ee_twist,
    geometric_jacobian,
    jacobian_det,
    joint_torques,
    manipulability,
    pose_and_jacobian,
    singularities,
)
from robo_teleop.core.kinematics.serial_chain import (  # noqa: F401
    JOINT_TYPES,
    SerialChain,
    dh_transform,
)
from robo_teleop.core.kinematics.urdf import (  # noqa: F401
    UNLIMITED_EFFORT,
    chain_to_urdf,
    link_transform,
)

__all__ = [
    'JOINT_TYPES',
    'SerialChain',
    'dh_transform',
    'REPRESENTATIONS',
    'Singularities',
    'analytical_jacobian',
    'condition_number',
    'condition_number_unchecked',
    'ee_twist',
    'geometric_jacobian',
    'jacobian_det',
    'joint_torques',
    'manipulability',
    'pose_and_jacobian',
    'singularities',
    'BRANCHES',
    'IkResult',
    'IkSolution',
    'ik_batch',
    'ik_closest',
    'ik_decoupled',
    'ik_dls',
    'STANDARD_GRAVITY',
    'gravity_torques',
    'jacobian_and_gravity',
    'UNLIMITED_EFFORT',
    'chain_to_urdf',
    'link_transform',
]
