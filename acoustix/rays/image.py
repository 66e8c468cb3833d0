"""Exact eigenrays of an isovelocity waveguide with a flat surface and a flat bottom (image method).

In water of constant sound speed ``c`` between a flat surface (depth 0) and a flat bottom (depth
``D``), every eigenray is a straight line in the "unfolded" waveguide, from an image of the source to
the receiver. Mirroring the water column at the surface and the bottom repeatedly puts surface images
at depths ``2jD`` and bottom images at ``(2j+1)D``; the source images are

====================  ==================  ==========
image depth           surface, bottom     parity
====================  ==================  ==========
``zs``                0, 0 (direct)       even
``-zs - 2kD``         k+1, k   (S, SBS..) odd
``2D - zs + 2kD``     k, k+1   (B, BSB..) odd
``zs - 2kD`` (k>=1)   k, k     (SB, ...)  even
``zs + 2kD`` (k>=1)   k, k     (BS, ...)  even
====================  ==================  ==========

(e.g. Jensen, Kuperman, Porter & Schmidt, *Computational Ocean Acoustics*, 2nd ed. 2011, sec. 3.2).
The delay is the unfolded length over ``c``; the angle of arrival is the unfolded angle; the launch
angle equals it for an even number of reflections and is its mirror for an odd number.

Angles are in radians from the horizontal, positive pointing down (depth grows downward), the
convention of Bellhop's arrivals files.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ImageArrivals:
    """Eigenrays of one or many receivers, one entry per path signature.

    All arrays have shape ``[..., n_paths]``, where ``...`` is the receivers' broadcast shape and the
    path axis follows :func:`image_path_signatures` (not sorted by delay).
    """

    delay_s: jnp.ndarray
    path_length_m: jnp.ndarray
    launch_angle_rad: jnp.ndarray
    arrival_angle_rad: jnp.ndarray
    n_surface: jnp.ndarray
    n_bottom: jnp.ndarray


def image_path_signatures(max_bounces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``2*max_bounces + 1`` paths with at most ``max_bounces`` boundary reflections.

    Returns:
        family [n_paths] (0 direct, 1 surface-first odd, 2 bottom-first odd, 3 even upward image,
        4 even downward image), k [n_paths] (image order), and the total bounce count [n_paths].
    """
    if max_bounces < 0:
        raise ValueError(f"max_bounces must be >= 0, got {max_bounces}")
    family, order, total = [0], [0], [0]
    for bounces in range(1, max_bounces + 1):
        if bounces % 2:  # odd: one more surface (S-first) or one more bottom (B-first) reflection
            k = (bounces - 1) // 2
            family += [1, 2]
            order += [k, k]
        else:  # even: SB... (image above) and BS... (image below)
            k = bounces // 2
            family += [3, 4]
            order += [k, k]
        total += [bounces, bounces]
    return np.array(family), np.array(order), np.array(total)


def image_arrivals(
    source_depth_m,
    receiver_range_m,
    receiver_depth_m,
    water_depth_m,
    sound_speed_m_s,
    max_bounces: int = 4,
) -> ImageArrivals:
    """Exact eigenrays from a source at range 0 to receivers, by the image method.

    Args:
        source_depth_m: source depth, 0 < zs < D.
        receiver_range_m: horizontal range(s) of the receivers, > 0; any shape.
        receiver_depth_m: receiver depth(s), broadcastable against ``receiver_range_m``.
        water_depth_m: flat water depth ``D``.
        sound_speed_m_s: constant sound speed ``c``.
        max_bounces: static; paths with up to this many surface plus bottom reflections are returned.

    Returns:
        :class:`ImageArrivals` with arrays of shape ``[..., 2*max_bounces + 1]``.

    Pure and differentiable in every array argument; ``jit``/``vmap`` freely.
    """
    family, order, _ = image_path_signatures(max_bounces)
    zs = jnp.asarray(source_depth_m)
    depth = jnp.asarray(water_depth_m)
    r = jnp.asarray(receiver_range_m)[..., None]
    z = jnp.asarray(receiver_depth_m)[..., None]
    k = jnp.asarray(order, dtype=jnp.result_type(float))
    fam = jnp.asarray(family)

    image_depth = jnp.select(
        [fam == 0, fam == 1, fam == 2, fam == 3],
        [zs + 0.0 * k, -zs - 2.0 * k * depth, 2.0 * depth - zs + 2.0 * k * depth, zs - 2.0 * k * depth],
        zs + 2.0 * k * depth,
    )
    n_surface = jnp.asarray(np.where(family == 1, order + 1, order))
    n_bottom = jnp.asarray(np.where(family == 2, order + 1, order))
    odd = jnp.asarray((family == 1) | (family == 2))

    dz = z - image_depth
    length = jnp.sqrt(r**2 + dz**2)
    arrival = jnp.arctan2(dz, r)
    launch = jnp.where(odd, -arrival, arrival)
    shape = length.shape
    return ImageArrivals(
        delay_s=length / sound_speed_m_s,
        path_length_m=length,
        launch_angle_rad=launch,
        arrival_angle_rad=arrival,
        n_surface=jnp.broadcast_to(n_surface, shape),
        n_bottom=jnp.broadcast_to(n_bottom, shape),
    )
