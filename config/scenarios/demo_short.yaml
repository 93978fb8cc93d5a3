# A short demo (the end-to-end test's): a 500 uCi Cs-137 source in a 6 x 5 x 3 m room, a flying
# robot starting at a random place, adaptive steps. Dwells end at 200 cones (or 60 s): with 100 the
# occupancy map stays too noisy for the 10 cm promise (docs/planning.md, "demo_short").
name: demo_short
bounds: [[0.0, 0.0, 0.0], [6.0, 5.0, 3.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 500.0, position: [4.0, 2.6, 1.4]}
background_cps: 5.0
robot: {start: [0.8, 0.8, 0.8], speed: 0.5, planar: false}
camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
extra:
  demo:
    speed: 10.0
    start_margin: 0.6
    nodes:
      mlem_imager: {min_cones: 200, max_dwell: 60.0}
      fim_planner: {step_mode: adaptive, standoff: 1.5, time_limit: 900.0, stop_spread: 0.10}
      radiation_mapper: {}
