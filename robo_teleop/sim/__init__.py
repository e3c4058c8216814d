"""The simulated slave: the only part of robo_teleop that imports PyBullet.

- :mod:`robo_teleop.sim.arm_sim`: the PyBullet world with the arm from the DH
  config, torque-controlled joints, friction, gravity, the wrist F/T sensor.
- :mod:`robo_teleop.sim.scene`: scene files (config/scenes/*.yaml) read into
  :class:`robo_teleop.core.planning.scene.Scene` and built as PyBullet bodies.
"""
