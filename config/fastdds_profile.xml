<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for every robo_teleop node (ros/runner.py sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it is already set).

  Why: each shared-memory listener thread waits on its port with a timeout of
  healthy_check_timeout_ms / 3 (1000 ms by default, so 333 ms). When a wake-up
  is missed as ports open and close while participants join or leave, the data
  waits in the port until that timeout: a 1 kHz node stalls for a third of a
  second with the default, for 33 ms at most with 100 ms here. 100 ms keeps the
  listeners' idle wake-ups rare (30 a second each) and a starved listener well
  inside the health check. The transports are Fast DDS's builtin pair, SHM then
  UDPv4.

  port_queue_capacity: a participant's shared-memory port holds 512 messages by
  default, shared by all of its readers; the recorder takes 8 topics at 1 kHz,
  so a stall of its listener longer than 64 ms (a loaded VM stalls processes
  for longer) overflows the port and the writers drop the rest. 8192 holds
  about 1 s of the recorder's traffic.
  segment_size: each writer's buffers wait in its segment (512 KB by default)
  until every reader has taken them; master_device writes ~0.9 MB/s, so 2 MB
  holds about 2 s of it for a stalled reader.

  leaseAnnouncement: a participant announces itself 5 times in its first 0.5 s,
  then every 3 s by default. When the first burst is lost (after other
  participants have just left, e.g. a node SIGKILLed) two participants find
  each other only at the next announcement, 3 s later: longer than
  ros_introspect's 3-s listen. Every 1 s bounds that at ~1 s, for a few
  hundred bytes a second per participant. The lease (20 s) is unchanged.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>robo_teleop_shm</transport_id>
        <type>SHM</type>
        <healthy_check_timeout_ms>100</healthy_check_timeout_ms>
        <port_queue_capacity>8192</port_queue_capacity>
        <segment_size>2097152</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>robo_teleop_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="robo_teleop" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>robo_teleop_shm</transport_id>
          <transport_id>robo_teleop_udp</transport_id>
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
  </profiles>
</dds>
