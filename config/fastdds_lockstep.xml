<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of umm's lockstep runs (the launcher names it in the nodes'
     FASTRTPS_DEFAULT_PROFILES_FILE and FASTDDS_DEFAULT_PROFILES_FILE unless the environment
     already names a profile). Fast DDS's own transports and discovery; only the reliable writers'
     heartbeat period is shorter: 50 ms instead of 3 s. A node that ends on its own (sim_node, a
     composed process) waits until every reliable subscriber acknowledged its last samples, and a
     subscriber acknowledges on a heartbeat: with the default that wait took up to ~3 s at the end
     of every run (measured: composed circle runs, sim done -> launcher done 2.6-3.2 s; with this
     profile 0.4-0.85 s). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="umm_lockstep_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
