"""Transmission loss: pressure fields from ray fans as sums of geometric hat or Gaussian beams.

* :func:`pressure_field` (:mod:`~acoustix.tl.field`): coherent, incoherent or semi-coherent field of a
  point source on a receiver grid, from the tracer's dynamic-ray ``q, p``.
* :class:`FieldSettings`: beam type and coherence (static); :class:`PressureField`: the result.
"""

from acoustix.tl.field import BEAMS, COHERENCE, FieldSettings, PressureField, pressure_field

__all__ = ["BEAMS", "COHERENCE", "FieldSettings", "PressureField", "pressure_field"]
