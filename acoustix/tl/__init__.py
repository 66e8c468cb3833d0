"""Transmission loss: pressure fields from ray fans as sums of geometric hat or Gaussian beams.

* :func:`pressure_field` (:mod:`~acoustix.tl.field`): coherent, incoherent or semi-coherent field of a
  point source on a receiver grid, from the tracer's dynamic-ray ``q, p``.
* :class:`FieldSettings`: beam type and coherence (static); :class:`PressureField`: the result.
* :func:`trial_steps_for`: the first (trial) step budget of a fan; :func:`smooth_step_m`: the longest
  tracer step the profile's ray curvature allows for a field (both host-side).
"""

from acoustix.tl.field import BEAMS, COHERENCE, FieldSettings, PressureField, pressure_field, smooth_step_m, trial_steps_for

__all__ = ["BEAMS", "COHERENCE", "FieldSettings", "PressureField", "pressure_field", "smooth_step_m", "trial_steps_for"]
