<?xml version="1.0" encoding="UTF-8" ?>
<!-- The hybrid structural control suite's default Fast DDS participant profile (hybrid_common.dds_profile):
     DDS on loopback and shared memory only. The UDPv4 transport is restricted to 127.0.0.1 (every socket bound
     there, discovery multicast joined on lo only), the built-in transports are off. hybrid-testbed
     discovery-range SUBNET does not use this file. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hybrid_loopback_udpv4</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>hybrid_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hybrid_loopback_only" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hybrid_loopback_udpv4</transport_id>
          <transport_id>hybrid_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
