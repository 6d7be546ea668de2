<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that `surge-sil run` gives its node processes (when you have set no profile of your
  own and the RMW is rmw_fastrtps_cpp). With a real Jazzy install:
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix surge_sil)/share/surge_sil/config/fastdds_sil.xml

  Only two timings of the reliable writers change; every other setting, discovery (range, domain)
  included, stays as ROS sets it.
  - heartbeatPeriod 50 ms instead of 3 s. A reader acknowledges data when it gets a heartbeat, so with
    3 s a node that waits on shutdown until its readers hold everything it published waits up to 3 s,
    and a sample a busy reader dropped is repaired only seconds later.
  - nackSupressionDuration 50 ms instead of 0 (the spelling is Fast DDS's). After each send the writer
    (re)starts this timer for every reliable reader; at 0 it expires at once, so every sample wakes the
    writer's event thread once per reader: a third of the graph's context switches in lockstep. A
    running timer is not restarted, so now the thread wakes at most once per 50 ms and reader. The cost:
    a NACK for a sample sent less than 50 ms ago waits until then (on loopback a repair is rare).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="surge_sil_reliable_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
