"""The robots the tests share, each loaded once per session from config/.

A :class:`~robo_teleop.core.kinematics.serial_chain.SerialChain` is immutable,
so one instance serves every test. ``conftest.py`` offers it as the ``puma``
fixture; module-level tables (parametrize, hypothesis strategies) import it.
"""
from robo_teleop.config.robot import load_chain

#: The slave: the PUMA 560 of config/robots/puma560.yaml.
PUMA = load_chain('puma560')
