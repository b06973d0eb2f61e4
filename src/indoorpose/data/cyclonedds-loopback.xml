<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS on one machine: the loopback interface, unicast discovery to 127.0.0.1 (loopback has no multicast
     on Linux). indoorpose's ROS 2 commands use it with -\-loopback; a ROS 2 node on the same machine uses it with
     export CYCLONEDDS_URI=file://THIS_FILE (rmw_cyclonedds_cpp). -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface address="127.0.0.1"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <MaxMessageSize>65500B</MaxMessageSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>50</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
    <Internal>
      <SocketReceiveBufferSize min="default"/>
    </Internal>
  </Domain>
</CycloneDDS>
