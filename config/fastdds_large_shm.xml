<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS participant profile with a 32 MiB shared-memory segment (the stock 512 KiB one is
     smaller than a 640x480 rgb8 frame, so such frames are mostly lost between processes).
     UDP stays on loopback (a graph on one machine). Load it in every process of the graph,
     e.g. for record:
     FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix stewart_vision)/share/stewart_vision/config/fastdds_large_shm.xml -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>big_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <maxMessageSize>8388608</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp_loopback</transport_id>
      <type>UDPv4</type>
      <!-- loopback only: this profile is for a graph on one machine -->
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="big_shm_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>big_shm</transport_id>
        <transport_id>udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
