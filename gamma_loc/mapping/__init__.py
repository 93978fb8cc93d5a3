"""Mapping: world maps of where sources are, built from imaged events.

Two variants behind one mapper-core protocol: :mod:`occupancy` (the paper's voxel map of
source-occupancy probability, Algorithm 1, per dwell sky image) and :mod:`mlem3d` (joint 3D
list-mode MLEM over every event of a mission). Pure numpy/numba/scipy (no ROS).
"""
