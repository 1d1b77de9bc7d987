<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14) profile that keeps every ROS 2 process on loopback: no builtin transports
  (no shared memory, no multicast, no other interface), one UDPv4 transport allowed only on
  127.0.0.1, and discovery by unicast to 127.0.0.1. Ports still follow ROS_DOMAIN_ID, so
  different domains stay apart. Used by the tests, the demo and CI through
  FASTRTPS_DEFAULT_PROFILES_FILE (scripts/env.sh, test/conftest.py); deployments pick their own.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>loopback_udpv4</transport_id>
        <type>UDPv4</type>
        <!-- Participants per domain on this host reachable through the initial peer, as in
             rmw_fastrtps' own localhost setup (the default, 4, is too few for the demo). -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="loopback_participant" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>loopback_udpv4</transport_id>
        </userTransports>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
