"""ros.runner's Fast DDS profile: where it points, that a user's own wins, what it sets."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from robo_teleop.ros.runner import FASTDDS_PROFILE_ENV, use_fastdds_profile

NS = {'dds': 'http://www.eprosima.com'}


def test_the_profile_is_the_config_file_unless_the_user_named_one():
    env: dict[str, str] = {}
    path = Path(use_fastdds_profile(env))
    assert path.is_absolute() and path.is_file() and env[FASTDDS_PROFILE_ENV] == str(path)
    mine = {FASTDDS_PROFILE_ENV: '/etc/my_fastdds.xml'}
    assert use_fastdds_profile(mine) == '/etc/my_fastdds.xml'


def test_the_profile_shortens_the_shared_memory_listeners_wait_and_keeps_both_transports():
    root = ET.parse(use_fastdds_profile({})).getroot()
    descriptors = {d.findtext('dds:transport_id', namespaces=NS): d
                   for d in root.iterfind('.//dds:transport_descriptor', NS)}
    assert {d.findtext('dds:type', namespaces=NS) for d in descriptors.values()} == \
        {'SHM', 'UDPv4'}
    shm = next(d for d in descriptors.values() if d.findtext('dds:type', namespaces=NS) == 'SHM')
    # a listener waits a third of it: 33 ms, not the default's 333 ms stall
    assert int(shm.findtext('dds:healthy_check_timeout_ms', namespaces=NS)) == 100
    participant = root.find('.//dds:participant', NS)
    assert participant.get('is_default_profile') == 'true'
    used = [t.text for t in participant.iterfind('.//dds:userTransports/dds:transport_id', NS)]
    assert used and set(used) <= set(descriptors)
    assert participant.findtext('.//dds:useBuiltinTransports', namespaces=NS) == 'false'
