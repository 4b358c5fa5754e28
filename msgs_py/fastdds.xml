<?xml version="1.0" encoding="UTF-8" ?>
<!-- The project's Fast DDS profile: every node process loads it (nodes/process.py sets
     FASTRTPS_DEFAULT_PROFILES_FILE to this file when it is unset; a profile of your own
     takes its place, this one is then not read). rmw_fastrtps applies each topic's ROS QoS
     over it; it changes one thing beyond ROS's QoS:

     heartbeatPeriod: a reliable writer asks its readers to acknowledge what they have every
     100 ms instead of Fast DDS's 3 s. A process that ends waits for those acknowledgements
     (nodes.process.flush), or the messages still in its history die with it: the simulator
     waited 1.8 s on average at a run's end for the next heartbeat. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="freeflyer_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
