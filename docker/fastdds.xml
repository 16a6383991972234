<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the XT28 containers (FASTDDS_DEFAULT_PROFILES_FILE).

  Containers do not share /dev/shm, but two Fast DDS participants on the same
  host (as Docker's bridge network makes them look) try the shared-memory
  transport first and then see each other's discovery yet never their data.
  This profile replaces the built-in transports with UDPv4 alone, so every
  participant talks over the compose network. Discovery stays the default
  simple discovery (multicast on the bridge network, ROS_DOMAIN_ID ports),
  announced every 0.3 s instead of 3 s, as the bring-up's node processes do
  (xt28_msgs_py/data/fastdds_discovery.xml says why): a service that starts
  later is matched within a fraction of a second.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>xt28_udpv4</transport_id>
        <type>UDPv4</type>
        <!-- the elevation grid (~2.5 kB) and every other message fit one datagram -->
        <maxMessageSize>65500</maxMessageSize>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="xt28_udp_only" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>xt28_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>300000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
