<?xml version="1.0" encoding="UTF-8" ?>
<!-- The package's Fast DDS participant profile (intarder_ros/nodes/dds_profile.py): a participant
     announces itself 30 times, 100 ms apart, when it starts (Fast DDS: 5 times), so a peer started
     within 3 s of it finds it at once instead of at its next announcement 3 s later. Transport and
     discovery range stay as ROS sets them (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: loopback only).
     Used only when no profile of your own is set (FASTRTPS_/FASTDDS_DEFAULT_PROFILES_FILE). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="intarder_ros" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements><count>30</count><period><nanosec>100000000</nanosec></period></initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
