<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant defaults for the NRV nodes (nrv fly sets FASTDDS_DEFAULT_PROFILES_FILE
     to this file unless the user set one). A participant that stops announcing itself (its
     process died) is dropped after 2 s, so a reliable writer is never held up by a dead
     reader for longer than that (Fast DDS's default is 20 s). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="nrv_participant" is_default_profile="true">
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
