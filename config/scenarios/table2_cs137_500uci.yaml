# The paper's Table II setting (section III-C) and gamma-loc demo's default scenario: a 500 uCi
# Cs-137 source at the centre of a 15 x 15 x 15 m space, a flying robot starting at a random place
# (drawn from --seed; robot.start below is for other tools), adaptive steps (eq. 14-15).
name: table2_cs137_500uci
bounds: [[0.0, 0.0, 0.0], [15.0, 15.0, 15.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 500.0, position: [7.5, 7.5, 7.5]}
background_cps: 5.0
robot: {start: [1.0, 1.0, 1.0], speed: 0.5, planar: false}
camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
extra:
  demo:
    speed: 10.0            # simulated seconds per wall second
    start_margin: 1.0      # m: the random start keeps this far from the bounds
    nodes:                 # the Table II protocol of `gamma-loc eval active` (docs/results.md)
      mlem_imager:
        min_cones: 50      # a dwell ends at 50 imageable events (far: a bearing is enough) ...
        dwell_floor: 15.0  # ... but not before 15 s (near: ~600 cones, one view's worth)
        max_dwell: 120.0   # ... or after 120 s (~1 cone/s at 7 m from 500 uCi)
      fim_planner:
        step_mode: adaptive
        standoff: 0.75     # m: the fit's information grows as r^-4 (docs/planning.md); the
                           # node's own default stays 2 m, for sources of unknown strength
        stop_sigma: 0.018  # m: the fit's position sigma that stops (Table II's value)
