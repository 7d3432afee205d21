<?xml version="1.0" encoding="UTF-8" ?>
<!--
  stewart_vision's Fast DDS transport profile, loaded by the package's executables through
  FASTRTPS_DEFAULT_PROFILES_FILE (unless the user has set that variable: then theirs is used).

  * Shared memory with a 64 MiB segment: the stock 512 KiB segment is smaller than one
    640x480 rgb8 frame (900 KiB), so such frames between processes on one machine were mostly
    lost. 64 MiB holds several 1280x960 frames (3.6 MiB each) per publisher.
  * UDPv4 on the loopback interface only (127.0.0.1), with 4 MiB socket buffers (the kernel
    clamps them to net.core.rmem_max / wmem_max). Discovery and data never leave the machine,
    whatever ROS_AUTOMATIC_DISCOVERY_RANGE says: this profile is for one machine. For nodes on
    several machines, set FASTRTPS_DEFAULT_PROFILES_FILE to a copy of this file with the
    interfaceWhiteList removed (or listing your interfaces) and raise the socket buffers (see
    docs/transport.md).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>stewart_vision_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
      <maxMessageSize>16777216</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>stewart_vision_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="stewart_vision_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>stewart_vision_shm</transport_id>
        <transport_id>stewart_vision_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <sendSocketBufferSize>4194304</sendSocketBufferSize>
      <listenSocketBufferSize>4194304</listenSocketBufferSize>
    </rtps>
  </participant>
</profiles>
