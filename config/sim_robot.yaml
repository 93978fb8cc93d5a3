# sim_robot parameters (ROS 2 params file); docs/planning.md
sim_robot:
  ros__parameters:
    start: [1.0, 1.0, 1.0]       # m, map frame
    start_yaw: 0.0               # rad
    speed: 0.5                   # m/s
    planar: false                # ground robot: never changes height
    rate: 20.0                   # Hz of /odom (node clock: follows /clock with use_sim_time)
    frame_id: odom               # /odom's frame, like a real stack; map -> odom on /tf
    map_frame: map
    map_to_odom: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # the localisation's correction (x y z r p y)
    publish_tf: true             # map -> odom -> base_link on /tf
    child_frame_id: base_link
    goal_topic: /goal_pose
    odom_topic: /odom
