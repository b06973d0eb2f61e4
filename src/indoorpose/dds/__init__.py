"""ROS 2 on the wire without a ROS install: message types, names and QoS as ROS 2's rmw layer puts them on DDS
(RTPS), through Eclipse Cyclone DDS's Python binding (``pip install 'indoorpose[ros2]'``).

Modules: :mod:`~indoorpose.dds.names` (topic and type name mangling), :mod:`~indoorpose.dds.qos` (the QoS profiles
of rclcpp), :mod:`~indoorpose.dds.messages` (IDL types built from rosbags' message definitions, conversion from
and to rosbags' message objects), :mod:`~indoorpose.dds.bus` (a participant publishing and subscribing by ROS
topic name), :mod:`~indoorpose.dds.replay` (``ros2 play``, ``ros2 echo``).
"""
