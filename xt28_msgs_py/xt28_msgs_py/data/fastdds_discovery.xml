<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the XT28 node processes on one machine: the bring-up
  with one process per node gives it to its nodes (FASTRTPS_DEFAULT_PROFILES_FILE, and the
  Fast DDS 3 name FASTDDS_DEFAULT_PROFILES_FILE) unless either is set already.

  With Fast DDS's defaults a participant that joins is matched by the others
  only at their next lease announcement, every 3 s: each node started after
  the first waited ~2.5 s before its topics matched (measured: a publisher
  matched a running subscriber 2.3-2.6 s after its participant was made).
  Announcing every 0.3 s matches it within 0.2 s, for a datagram per
  participant every 0.3 s on loopback. Everything else stays the default.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="xt28_quick_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>300000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
