"""Smooth feasible joint trajectories to goals: profiles, Cartesian lines, planners."""
from __future__ import annotations

from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.params import Param
from robo_teleop.ros.runner import run_node

NODE_NAME = 'trajectory_generator'


class TrajectoryGenerator(TeleopNode):
    """Smooth feasible joint trajectories to goals: profiles, Cartesian lines, planners."""

    PARAMETERS = (
        Param('profile', 'quintic', 'time profile',
              choices=('linear', 'cubic', 'quintic', 'lspb', 'min_time')),
        Param('planner', 'direct', 'path planner',
              choices=('direct', 'cartesian', 'potential_field', 'prm')),
        Param('sample_rate_hz', 100.0, 'trajectory point rate', 'Hz', range=(1.0, 1000.0)),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)


def main(args=None) -> int:
    return run_node(TrajectoryGenerator, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
