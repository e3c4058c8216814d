"""Records every topic of the graph, raw CDR, into a rosbag2 MCAP folder."""
from __future__ import annotations

from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.params import Param
from robo_teleop.ros.runner import run_node

NODE_NAME = 'recorder'


class Recorder(TeleopNode):
    """Records every topic of the graph, raw CDR, into a rosbag2 MCAP folder."""

    PARAMETERS = (
        Param('output', '', 'bag folder to write (empty: do not record)'),
        Param('topics', ['all'], "topics to record ('all': every topic of the graph)"),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)


def main(args=None) -> int:
    return run_node(Recorder, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
