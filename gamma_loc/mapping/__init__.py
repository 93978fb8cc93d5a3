"""Mapping: world maps of where sources are, built from imaged events.

One stage, one mapper-core protocol (:mod:`gamma_loc.mapping.protocol`), two variants chosen by
:func:`gamma_loc.mapping.factory.make_mapper`: ``occupancy`` (:mod:`.occupancy`, the paper's
voxel map of source-occupancy probability, Algorithm 1, per dwell sky image) and ``mlem3d``
(:mod:`.mlem3d`, joint 3D list-mode MLEM over every event of a mission + point-source fits).
Both give the one source table (:mod:`gamma_loc.estimation.table`). Pure numpy/numba/scipy (no
ROS).
"""
