<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for the two sites on two network namespaces (scripts/two_sites.py,
  docs/link.md "Two hosts"): UDPv4 only, so that every sample between the sites crosses
  the veth pair and its loss.

  Why not the project's profile (fastdds_profile.xml): its shared-memory transport would
  carry the samples around the veth. Network namespaces do not separate /dev/shm, and
  Fast DDS takes two participants for the same host (the same host id in their GUIDs)
  and hands them the shared memory. Data sharing, which also goes through /dev/shm, is
  off for the same reason.

  Discovery is the environment's: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (multicast, which
  in a namespace reaches only lo and the veth) and ROS_STATIC_PEERS, the other site's
  veth address, which finds it even where multicast is lost.

  Socket buffers: the slave site's recorder takes every stream of both sites; the
  kernel's default 208 KB receive buffer holds about 0.1 s of it, less than a stall of a
  loaded 2-core machine. 4 MB, as far as net.core.rmem_max allows.

  leaseAnnouncement every 1 s as in fastdds_profile.xml (why: there): with 5 % loss a
  lost first announcement is the common case here.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>robo_teleop_udp_only</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="robo_teleop_two_sites" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>robo_teleop_udp_only</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>1</sec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="robo_teleop_two_sites_writer" is_default_profile="true">
      <qos>
        <data_sharing>
          <kind>OFF</kind>
        </data_sharing>
      </qos>
    </data_writer>
    <data_reader profile_name="robo_teleop_two_sites_reader" is_default_profile="true">
      <qos>
        <data_sharing>
          <kind>OFF</kind>
        </data_sharing>
      </qos>
    </data_reader>
  </profiles>
</dds>
