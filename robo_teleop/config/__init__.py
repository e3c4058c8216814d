"""The YAML loaders: config/ files (robots, devices, sessions, scenes) -> core objects.

Relative paths are looked up under ``config/`` (the checkout's, or the
installed share copy); every error names the file and the field.
"""
from robo_teleop.config.device import DEFAULT_DEVICE, load_device_config
from robo_teleop.config.paths import config_dir, config_path, load_yaml_dict
from robo_teleop.config.robot import (
    load_chain,
    load_home_q,
    load_link_radii,
    load_robot_dict,
    robot_config_path,
)
from robo_teleop.config.scene import load_scene
from robo_teleop.config.session import DEFAULT_SESSION, load_session

__all__ = [
    'DEFAULT_DEVICE',
    'DEFAULT_SESSION',
    'config_dir',
    'config_path',
    'load_chain',
    'load_device_config',
    'load_home_q',
    'load_link_radii',
    'load_robot_dict',
    'load_scene',
    'load_session',
    'load_yaml_dict',
    'robot_config_path',
]
