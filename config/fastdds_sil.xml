<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that `surge-sil run` gives its node processes (when you have set no profile of your
  own and the RMW is rmw_fastrtps_cpp). With a real Jazzy install:
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix surge_sil)/share/surge_sil/config/fastdds_sil.xml

  Only the reliable writers' heartbeat period changes: 50 ms instead of Fast DDS's 3 s. A reader
  acknowledges data when it gets a heartbeat, so with 3 s a node that waits on shutdown until its
  readers hold everything it published waits up to 3 s, and a sample a busy reader dropped is repaired
  only seconds later. Every other setting, discovery (range, domain) included, stays as ROS sets it.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="surge_sil_reliable_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
