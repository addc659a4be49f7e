<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a robot stack that runs on ONE host (all nodes on one machine):
  shared-memory segments large enough for a full 10^5-particle cloud (5.6 MB) in one piece,
  and UDP on the loopback interface only (discovery never leaves the machine).
  Use: export FASTRTPS_DEFAULT_PROFILES_FILE=<install>/share/motion_model_ros/config/fastdds_single_host.xml
  for every process of the stack (publisher and subscribers alike). Costs about 140 MiB of
  shared memory per process. Not for stacks spanning several machines: nothing would reach them.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>134217728</segment_size>
      <maxMessageSize>67108864</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="large_shm" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
