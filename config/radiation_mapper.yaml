# radiation_mapper parameters (ROS 2 params file). Descriptions and allowed ranges:
#   ros2 param describe /radiation_mapper <name>   or docs/mapping.md
radiation_mapper:
  ros__parameters:
    mode: occupancy                             # occupancy (the paper) | mlem3d (docs/beyond.md)
    estimator: fit                              # fit (list-mode ML; docs) | map (components)
    bounds: [0.0, 0.0, 0.0, 15.0, 15.0, 15.0]   # map box [xmin, ymin, zmin, xmax, ymax, zmax], m
    voxel_size: 0.10                            # m (the paper's 10 cm)
    occupancy_threshold: 0.5                    # Algorithm 1: p >= this is a positive measurement
    alpha_mode: counts                          # counts | moving_average | listing (docs/mapping.md)
    source_threshold: 0.5                       # sources: components of m_p >= this
    source_relative_threshold: 0.7              # core: m_p >= this x the component's peak
    min_source_voxels: 1
    max_sources: 10                             # per isotope
    publish_threshold: 0.5                      # voxels published on /radiation_map/voxels
    max_published_voxels: 500000
    voxels_min_period: 2.0                      # s: at most one voxel cloud per 2 s (0: each update)
    voxels_change_only: true                    # an unchanged cloud is not resent
    map_frame: map
    tf_hold_s: 5.0     # s a moving TF edge (a slow map -> odom) is held past its newest sample
    tf_wait_s: 20.0    # s an odometry stamp waits for TF, then its pose is dropped
    snapshot_path: ~/.ros/gamma_loc/radiation_map.npz   # '' disables persistence
    restore: true
    image_topic: /gamma_camera/image
    dwell_topic: /gamma_camera/dwell
