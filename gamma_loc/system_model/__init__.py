"""The camera's near-field system model, shared by 3D reconstruction and source fitting.

How a point source at a world position produces imaged events: the list-mode data of one energy
window (:mod:`data`: world cones + the camera trajectory), the cone kernel with 1/r^2, air and
optional known boxes (:mod:`near_field`), the camera's absolute response (:mod:`response`) and
the model settings. Kept apart from reconstruction (``mapping.mlem3d``) and fitting
(``estimation``) as CORESI and MEGAlib do. Pure numpy/numba (no ROS).
"""
