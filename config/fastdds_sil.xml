<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that `surge-sil run` and `ros2 launch surge_sil sil.launch.py` give their node
  processes (when you have set no profile of your own and the RMW is rmw_fastrtps_cpp). For nodes you
  start yourself with `ros2 run` on a Jazzy install:
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix surge_sil)/share/surge_sil/config/fastdds_sil.xml

  Two timings of the reliable writers and one of discovery change; every other setting, discovery range,
  peers and domain included, stays as ROS sets it.
  - heartbeatPeriod 50 ms instead of 3 s. A reader acknowledges data when it gets a heartbeat, so with
    3 s a node that waits on shutdown until its readers hold everything it published waits up to 3 s,
    and a sample a busy reader dropped is repaired only seconds later.
  - nackSupressionDuration 50 ms instead of 0 (the spelling is Fast DDS's). After each send the writer
    (re)starts this timer for every reliable reader; at 0 it expires at once, so every sample wakes the
    writer's event thread once per reader: a third of the graph's context switches in lockstep. A
    running timer is not restarted, so now the thread wakes at most once per 50 ms and reader. The cost:
    a NACK for a sample sent less than 50 ms ago waits until then (on loopback a repair is rare).
  - leaseAnnouncement 250 ms instead of 3 s: how often a participant re-announces itself. In 5 of 12
    runs of a graph started right after another (surge-sil run, controller all) every node had been
    built yet the graph matched only 2.5-2.9 s later, at the next announcement; with 250 ms, 0 of 12
    waited more than 0.52 s. The cost is four small discovery messages a second per participant; the
    lease (how long a silent participant is kept) stays 20 s.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="surge_sil_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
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
