<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS 2.14 participant defaults for the NRV nodes when the user leaves loopback
     (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET or SYSTEM_DEFAULT, or ROS_STATIC_PEERS set): Fast DDS's own
     transports and discovery (every interface, multicast), only the 2 s lease of fastdds_nrv.xml:
     a participant that stops announcing itself (its process died) is dropped after 2 s. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="nrv_participant_lan" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>400000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
