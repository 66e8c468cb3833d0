"""Localisation: a receiver's position from its observed multipath delays.

* :mod:`~acoustix.localisation.models`: delay models ``(range_m, depth_m) -> (delay_s, valid)``
  (:class:`ImageDelayModel`, exact for isovelocity water; :class:`EigenrayDelayModel`, the ray tracer);
  :mod:`~acoustix.localisation.layered`: :class:`~acoustix.localisation.layered.LayeredDelayModel`,
  exact closed-form eigenrays in C-linear water over a flat bottom.
* :mod:`~acoustix.localisation.gradient`: the gradient-refined localiser (:func:`localise`; coarse
  grid, robust Levenberg-Marquardt, ambiguity test) in a :class:`SearchBox`.
* :mod:`~acoustix.localisation.exhaustive`: the thesis's exhaustive ray matching (section 7.1).
* :mod:`~acoustix.localisation.uncertainty`: delay Jacobians, covariance, the CRLB.
* :mod:`~acoustix.localisation.joint`: self-calibrating fixes, the position (of one ping or many)
  with the ocean (sound speed, water depth, source depth, profile coefficients);
  :mod:`~acoustix.localisation.identifiability`: their Fisher information, CRLB with the ocean
  unknown vs known, and rank / condition checks.
* :mod:`~acoustix.localisation.amplitudes`: the bottom sound speed from arrival amplitudes (image
  paths, Rayleigh bottom), jointly with position, ocean and a per-ping gain.
"""

from acoustix.localisation.amplitudes import AmplitudeJointFix, AmplitudeParametrisation, ImageAmplitudeModel, joint_fit_with_amplitudes
from acoustix.localisation.exhaustive import ExhaustiveFix, ExhaustiveSettings, FanTable, fan_table, launch_fan
from acoustix.localisation.gradient import (
    GradientFix, GradientSettings, SearchBox, candidate_cost, localise, localise_batch, localise_one, search_box,
)
from acoustix.localisation.joint import (
    ImageParametrisation, JointFix, JointSettings, ProfileParametrisation, image_parametrisation, joint_localise_one, joint_localise_pings,
)
from acoustix.localisation.models import DelayModel, EigenrayDelayModel, ImageDelayModel
from acoustix.localisation.uncertainty import crlb, delay_jacobian, position_covariance

__all__ = [
    "AmplitudeJointFix", "AmplitudeParametrisation", "ImageAmplitudeModel", "joint_fit_with_amplitudes", "DelayModel", "EigenrayDelayModel", "ExhaustiveFix", "ExhaustiveSettings", "FanTable", "GradientFix", "GradientSettings",
    "ImageDelayModel", "ImageParametrisation", "JointFix", "JointSettings", "ProfileParametrisation", "SearchBox", "candidate_cost",
    "crlb", "delay_jacobian", "fan_table", "image_parametrisation", "joint_localise_one", "joint_localise_pings", "launch_fan",
    "localise", "localise_batch", "localise_one", "position_covariance", "search_box",
]
