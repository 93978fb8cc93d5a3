"""Scenario texts that several end-to-end tests serve through ``gamma-loc sim-camera``."""

# A planar robot 1 m from a 400 uCi Cs-137 source, camera 0.5 m above the base.
ROOM_CS137_PLANAR = """\
bounds: [[0.0, 0.0, 0.0], [6.0, 6.0, 3.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 400.0, position: [2.0, 1.0, 1.0]}
background_cps: 5.0
robot: {start: [1.0, 1.0, 0.0], speed: 0.5, planar: true}
camera_mount: [0.0, 0.0, 0.5, 0.0, 0.0, 0.0]
"""
