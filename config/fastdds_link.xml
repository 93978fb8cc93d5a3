<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS pacing for a radio link of 2 Mbit/s or more between robot and base station
     (docs/ros.md, "Two hosts"): every writer of a process sends asynchronously through one
     flow controller of at most 7500 bytes per 50 ms (150 kB/s, 1.2 Mbit/s), so a burst (a sky
     image is 65 kB per subscriber) is spread out instead of overflowing the radio's queue, whose
     drops make reliable DDS resend and the link collapse. Use on both hosts:
       export FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/config/fastdds_link.xml
       export RMW_FASTRTPS_PUBLICATION_MODE=AUTO   # let this file set the publication mode
     Scale max_bytes_per_period with the link: about 60 % of it per process. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="radio_link" is_default_profile="true">
    <rtps>
      <flow_controller_descriptor_list>
        <flow_controller_descriptor>
          <name>radio</name>
          <scheduler>FIFO</scheduler>
          <max_bytes_per_period>7500</max_bytes_per_period>
          <period_ms>50</period_ms>
        </flow_controller_descriptor>
      </flow_controller_descriptor_list>
    </rtps>
  </participant>
  <data_writer profile_name="radio_writer" is_default_profile="true">
    <qos>
      <publishMode>
        <kind>ASYNCHRONOUS</kind>
        <flow_controller_name>radio</flow_controller_name>
      </publishMode>
    </qos>
  </data_writer>
</profiles>
