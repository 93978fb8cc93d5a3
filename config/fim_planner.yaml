# fim_planner parameters (ROS 2 params file). Descriptions and allowed ranges:
#   ros2 param describe /fim_planner <name>   or docs/planning.md
fim_planner:
  ros__parameters:
    bounds: [0.0, 0.0, 0.0, 15.0, 15.0, 15.0]   # where waypoints may go, m (map frame)
    # obstacles: [3.0, 3.0, 0.0, 3.1, 3.5, 0.3]   # boxes to avoid, 6 values each
    #   [xmin, ymin, zmin, xmax, ymax, zmax, ...]; default none (an empty [] is not a valid
    #   ROS parameter value in a params file, so leave the key out for no obstacles)
    margin: 0.25                 # clearance from bounds and obstacles, m
    step_mode: adaptive          # adaptive (eq. 14-15, averaged) | fixed
    fixed_step: 2.0              # m, for step_mode fixed
    eta_r: 0.50                  # eq. 14
    eta_b: 0.15                  # eq. 15
    xi: 50.0
    alpha: 0.602
    min_step: 0.1                # adaptive clamp (guards the no-information case), m
    max_step: 6.0
    approach_ratio: 0.25         # adaptive: straight at the estimate once spread < this x gap (0.0 = off)
    approach_margin: 2.0         # ... ending this many spreads outside the standoff
    planar: false                # ground robot: stay at the first dwell's height
    standoff: 2.0                # m from the estimate (at 1 m the 10 cm map aliases; docs)
    q0: 0.0                      # photons/s on the crystal at 1 m; 0 = estimate from counts
    nominal_dwell: 0.0           # s assumed for the next dwell; 0 = median of past dwells
    bearing_sigma: 0.05          # rad, bearing sigma of one dwell's image
    stop_rule: sigma             # sigma: the fit's position sigma < stop_sigma | spread (paper)
    stop_sigma: 0.02             # m (rule sigma; docs/planning.md)
    stop_spread: 0.15            # m (rule spread: the paper's stopping rule)
    stop_geometry: 0.15          # m: ... and the dwells' bearing CRLB is below this (0 = off)
    time_limit: 1800.0           # s (30 min)
    max_waypoints: 200
    isotope: ""                  # "" = any
    camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # base_link -> gamma_camera
    map_wait: 5.0                # wall s to wait for the map of a dwell
    map_frame: map
    tf_hold_s: 5.0     # s a moving TF edge (a slow map -> odom) is held past its newest sample
    tf_wait_s: 20.0    # s an odometry stamp waits for TF, then its pose is dropped
    state_file: ~/.ros/gamma_loc/fim_planner_state.json   # '' disables persistence
    restore: true
    state_period: 1.0
    azimuth_steps: 72
    elevation_steps: 37
    # several sources (beyond the paper, docs/beyond.md s.5): needs radiation_mapper mode mlem3d
    strategy: single             # single: the paper's planner | multi: every fitted source
    multi_stop_sigma: 0.06       # m: a source is done below this position sigma
    multi_switch_ratio: 2.0      # keep the served source unless another is this much worse
    multi_explore_step: 4.0      # m: longest exploration leg
    multi_coverage_cell: 1.5     # m
    multi_explore_activity: 100.0  # uCi: a cell is observed when a source this strong ...
    multi_explore_cones: 30.0    # ... there would have given this many imaged events
