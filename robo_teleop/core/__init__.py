"""Pure numpy robotics: no rclpy, no pybullet, no matplotlib below here.

One subpackage per domain, each naming its API in ``__all__``
(docs/design.md, "Layout"):

- :mod:`~robo_teleop.core.math`: rotations, quaternions, transforms, velocities,
  validation, filters, timing statistics;
- :mod:`~robo_teleop.core.kinematics`: serial chains (DH), their code generator,
  Jacobians, closed-form and numeric IK, gravity, URDF;
- :mod:`~robo_teleop.core.device`: the haptic master device and the operator's hand;
- :mod:`~robo_teleop.core.planning`: time scalings, paths, potential fields, PRM,
  collision, scenes, the planner;
- :mod:`~robo_teleop.core.teleop`: the bilateral controller, clutch, rate control,
  force feedback, safety, the joint servo.

:mod:`~robo_teleop.core.params` declares the settings a node exposes as parameters.
"""
