<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile: ROS 2 traffic between the processes of this machine only, through
     shared memory, with a segment large enough for camera frames (docs/ros.md, "Large images
     over Fast DDS"). No network socket is opened: discovery too runs over shared memory, so
     every process that should talk to the node (camera driver, lanetorch play, rviz2) needs
     this profile:
       export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/lanetorch/ros/fastdds_shm.xml
     The tests and benchmarks/bench_ros_nodes.py run with it. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>lanetorch_shm</transport_id>
      <type>SHM</type>
      <!-- 32 MiB: the 10 unacknowledged 1242x375 bgr8 frames (1.4 MB each) a reliable
           writer of depth 10 may hold, twice over -->
      <segment_size>33554432</segment_size>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="lanetorch_shm_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>lanetorch_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
