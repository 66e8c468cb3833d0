"""Rays: the batched tracer, eigenrays and arrivals.

* :func:`trace_fan` (:mod:`~acoustix.rays.trace`): a fan of rays stepped together in arc length; its three
  modes are also their own functions: :func:`trace_trajectories` (every step), :func:`trace_final`
  (final state) and :func:`trace_sampled` (the state at given ranges).
* :mod:`~acoustix.rays.image`: the exact image method for an isovelocity waveguide with flat,
  parallel boundaries; the closed-form truth the tracer is checked against.
"""

from acoustix.rays.image import ImageArrivals, image_arrivals, image_path_signatures
from acoustix.rays.trace import RayFan, RayState, steps_needed, trace_fan, trace_final, trace_sampled, trace_trajectories

__all__ = ["ImageArrivals", "RayFan", "RayState", "image_arrivals", "image_path_signatures", "steps_needed", "trace_fan", "trace_final",
           "trace_sampled", "trace_trajectories"]
