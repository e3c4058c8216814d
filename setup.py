"""ament_python package robo_teleop: `pip install -e .` or `colcon build`."""
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = 'robo_teleop'
EXECUTABLES = ('master_device', 'slave_sim', 'kinematics', 'trajectory_generator',
               'bilateral_controller', 'recorder', 'link', 'live_view')


def config_data_files():
    """Every file under config/, installed under share/robo_teleop/config/."""
    by_dir = {}
    for path in sorted(Path('config').rglob('*')):
        if path.is_file():
            by_dir.setdefault(f'share/{PACKAGE}/{path.parent.as_posix()}', []).append(
                path.as_posix())
    return list(by_dir.items())


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        *config_data_files(),
    ],
    install_requires=['setuptools', 'numpy', 'pyyaml'],
    zip_safe=True,
    maintainer='robo_teleop developers',
    maintainer_email='dev@robo-teleop.invalid',
    description='Teleoperated robot arm as a ROS 2 Jazzy node graph',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            f'{exe} = {PACKAGE}.nodes.{exe}:main' for exe in EXECUTABLES
        ],
    },
)
