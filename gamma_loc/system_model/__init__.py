"""The system model: how a point source at a world position produces imaged events.

What the camera would record, and nothing about how it is measured or inverted (system model,
sensitivity and reconstruction kept apart, as MEGAlib and CORESI do):

- :mod:`area`: the effective area A(w) for imaged events, the one formula (numba and numpy);
- :mod:`response`: :class:`~response.ResponseModel` (A's coefficients, air, kernel capture) per
  isotope window and :func:`~response.load_response`, which *reads* a calibration (disk cache,
  then the ``responses.json`` shipped with the package) and never runs the Monte Carlo; the
  calibration procedure is :mod:`gamma_loc.calibration`;
- :mod:`near_field`: the list-mode kernel t_i(x) (geometry g, ring profile, Klein-Nishina,
  optional known boxes) and the trajectory-integrated sensitivity S(x), with analytic
  gradients (numba kernels on grouped arrays: :class:`~near_field.EventArrays`,
  :class:`~near_field.PoseSamples`, :class:`~near_field.ModelConstants`);
- :mod:`data`: :class:`~data.ListModeData`, one window's world cones + trajectory + response;
- :mod:`settings`: :class:`~settings.ModelSettings` (ring profile, floors, clamps).

Reconstruction (``mapping.mlem3d``) and estimation (``estimation``) build on it; pure
numpy/numba (no ROS, no simulator).
"""
