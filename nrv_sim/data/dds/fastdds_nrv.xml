<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS 2.14 participant defaults for the NRV nodes: loopback only (docs/ros.md, "DDS on loopback").
     Loaded through FASTRTPS_DEFAULT_PROFILES_FILE (scripts/env.sh, nrv fly, every node: unless the user set
     one) as the default participant profile; ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is what selects it.
     - Transport: only UDPv4 restricted to 127.0.0.1 (useBuiltinTransports false: every UDP socket,
       receiving and sending, is bound to 127.0.0.1), with 4 MiB socket buffers (the kernel caps them at
       net.core.rmem_max / wmem_max).
     - No shared-memory transport, on purpose: a Fast DDS SHM port is guarded by an interprocess mutex
       that every writer to that reader takes; a reader process killed while holding it makes each send
       to it wait Fast DDS's 1 s lock timeout (BOOST_INTERPROCESS_TIMEOUT_WHEN_LOCKING_DURATION_MS) until
       the lease below drops the dead reader, and rclpy's publish holds the GIL meanwhile, so the whole
       surviving process (its flight and its fault watcher) stood still for 1-3 s. Over UDP a dead
       reader's port is a closed socket and nothing waits on it (docs/ros.md, "Faults"). SHM also left a
       4 MiB segment in /dev/shm for every killed process.
     - Discovery: unicast on 127.0.0.1 only, no multicast locator; peers found at 127.0.0.1 (initial peer,
       participant ids 0..31 probed, as rmw_fastrtps's own LOCALHOST mode does).
     - A participant that stops announcing itself (its process died) is dropped after 2 s, so a reliable
       writer is never held up by a dead reader for longer than that (Fast DDS's default is 20 s).
     rmw_fastrtps_cpp 8.4's LOCALHOST mode adds a UDPv4 transport of its own without an allow-list
     (bound to 0.0.0.0 and to every interface's address); the NRV nodes therefore create their
     participant with the range left to this profile (nrv_ros.common.rclpy_init). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>nrv_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="nrv_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>nrv_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>400000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
