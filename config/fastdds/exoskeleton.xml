<?xml version="1.0" encoding="UTF-8" ?>
<!--
  HEXO on two computers: Fast DDS profile of the exoskeleton (10.213.0.1; the other computer is 10.213.0.2).
  Load it with  FASTRTPS_DEFAULT_PROFILES_FILE=<this file>  (Fast DDS 2.x, ROS 2 Jazzy; also set
  FASTDDS_DEFAULT_PROFILES_FILE for Fast DDS 3.x) and  ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, one
  ROS_DOMAIN_ID for both computers. See docs/two_computers.md.

  - UDPv4 only (no shared memory: processes on the two computers cannot share it, and one
    transport for all keeps the behaviour the same inside a computer and across the link).
  - Discovery by unicast initial peers: this computer's own processes (127.0.0.1) and the other
    computer (10.213.0.2); no multicast is needed on the link (a wearer's Wi-Fi or a point-to-point
    cable often drops it). maxInitialPeersRange 16: up to 16 ROS processes per computer and domain
    (each takes the next participant id, i.e. the next unicast port pair).
  - Reliable writers heartbeat every 50 ms: a reliable sample lost on the link is repaired
    within about 50 ms plus one round trip (Fast DDS default: 3 s).
  - Replace the addresses with your computers' when you deploy.
-->
<dds>
  <profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hexo_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>16</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hexo_exoskeleton" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hexo_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
            <locator><udpv4><address>10.213.0.2</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
    <!-- Reliable writers announce what they sent every 50 ms (Fast DDS default: 3 s), so a sample
         lost on the link (a heel-strike event, new weights, a status change) is asked for again
         and repaired within about one heartbeat period plus a round trip, not seconds later. -->
    <data_writer profile_name="hexo_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
