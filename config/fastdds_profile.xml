<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile used by default by every fan_ros node (nodes set FASTRTPS_DEFAULT_PROFILES_FILE to this
  file unless it is already set). Why: a 480x640 rgb8 frame (921,600 bytes) does not fit Fast DDS's default
  shared-memory segment and falls back to fragmented UDP (30-55 ms mean latency measured here); a 16 MiB
  segment carries four D435 streams through shared memory at about 2 ms.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>fan_ros_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>fan_ros_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="fan_ros_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>fan_ros_shm</transport_id>
        <transport_id>fan_ros_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
