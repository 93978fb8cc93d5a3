# mlem_imager parameters (ROS 2 params file). Descriptions and allowed ranges:
#   ros2 param describe /mlem_imager <name>   or docs/imaging.md
mlem_imager:
  ros__parameters:
    isotopes: ["Cs-137"]            # one image per entry: isotope name or "LO:HI" keV window
    camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # base_link -> gamma_camera x y z roll pitch yaw
    # dwells
    settle_time: 1.0                # s still before a dwell starts
    max_dwell: 120.0                # s
    min_cones: 400                  # imageable events (>= 2 hits, in a window) end a dwell
    position_tolerance: 0.02        # m of movement that still counts as standing still
    angle_tolerance_deg: 2.0
    min_duration: 1.0               # shorter dwells are dropped
    dwell_floor: 0.0                # s: a dwell lasts this long even if min_cones came sooner
    assume_static: false            # true: no /odom, camera fixed at the map origin
    # free-moving imaging (beyond the paper; docs/beyond.md)
    motion: dwell                   # dwell: image where the robot stands still | free: slices
    slice_s: 10.0                   # motion free: s per slice (one dwell record each)
    max_gap_s: 0.5                  # motion free: events this far from any odometry are dropped
    # imaging
    resolution_deg: 2.0             # equirectangular 4pi sky grid (90 x 180 at 2 deg)
    iterations: 30                  # MLEM iterations
    tolerance: 0.0                  # early stop on sum|change|/events (0: run all iterations)
    window_fwhm: 1.5                # energy window half-width in FWHM of the line
    max_sigma_deg: 30.0             # wider cones are not imaged
    kernel_cutoff_sigma: 2.0        # ring kernel truncation
    sequencing: likelihood          # likelihood | largest_first
    sensitivity: analytic           # analytic | uniform
    peak_min_separation_deg: 20.0
    peak_min_relative: 0.2
    # topics and frames
    events_topic: /gamma_camera/events
    odom_topic: /odom
    image_topic: /gamma_camera/image
    dwell_topic: /gamma_camera/dwell
    camera_frame: gamma_camera
    base_frame: base_link        # the mount hangs from it
    publish_mount: false         # own the mount: latch it on /tf_static (up --sim sets true)
    map_frame: map
    tf_hold_s: 5.0     # s a moving TF edge (a slow map -> odom) is held past its newest sample
    tf_wait_s: 20.0    # s an odometry stamp waits for TF, then its pose is dropped
    diagnostics_period: 1.0
