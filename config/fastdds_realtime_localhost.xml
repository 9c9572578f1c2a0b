<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile of umm's real-time runs on one host (launcher -realtime with
     ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, its default: fastdds_realtime.xml otherwise) unless the
     environment already names a profile. As fastdds_realtime.xml, with the UDPv4 transport on the
     loopback interface only, so that discovery stays on this host as LOCALHOST says even though the
     profile replaces Fast DDS's built-in transports (measured: the same publish cost).
     UDPv4 only, no shared-memory transport: measured on a 2-core machine (docs/launcher.md,
     "Real time"), a JointState published to a subscriber in another process cost 47 / 79 / 124 us
     (p50 / p90 / p99) over UDPv4 against 83 / 120 / 328 us with Fast DDS's default transports
     (shared memory first), and the composed 1 kHz loop with the recorder in its own process
     missed 1.6-3.5 % of its periods against 7.7-10.2 %. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>umm_udpv4</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="umm_realtime" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>umm_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
