"""Transmission loss: the pressure field of a ray fan as a sum of beams (Bellhop's 'G' and 'B' beams).

Every ray of the fan carries a beam whose width comes from the dynamic-ray spreading ``q`` the tracer
integrates (:mod:`acoustix.rays.trace`). The fan is sampled exactly at every receiver range (dense
output, so a receiver never sits between two approximated steps); a receiver at depth ``z_r`` sees the
ray crossing its range at depth ``z`` through the foot of the normal from the receiver to the ray:
normal distance ``n = |z_r - z| cos(theta)`` and arc offset ``ds = (z_r - z) sin(theta)``, where the
spreading and the delay are continued linearly, ``q_f = q + ds c p``, ``tau_f = tau + ds / c``
(the same construction as Bellhop's ``InfluenceGeoHatCart`` / ``InfluenceGeoGaussianCart``, Porter
2011, *The BELLHOP Manual*, sec. on beam influence; Jensen et al. 2011, sec. 3.3.3).

Beam weights, with ``d_alpha`` the launch-angle spacing (rad) and ``w = |q_f| d_alpha`` the
geometric half-width (m):

* geometric hat ('G'): ``W = max(0, 1 - n / w)``;
* Gaussian ('B'): ``sigma = max(w, min(0.2 f tau, pi lambda))``, ``W = exp(-n^2 / (2 sigma^2)) w / sigma``
  within ``4 sigma``, and a ``1/sqrt(2 pi)`` normalisation (the sum of unit-spaced Gaussians).

Each contributes ``A = prod|R| sqrt(c cos(theta0) / (c_s |q_f| r)) 10^(-alpha L/20000) W``
(point source, cylindrical spreading; Jensen et al. 2011, eq. 3.64) with phase
``arg R + (pi/2) n_caustic - omega tau_f``. Coherent: ``p = -sum A exp(i phase)``; incoherent:
``p = -sqrt(sum A0^2 W)`` with ``A = A0 W`` (``sqrt(2 pi) A0^2 W`` for Gaussian beams); semi-coherent: incoherent with the
Lloyd-mirror source pattern ``sqrt(2) |sin(k z_s sin theta0)|`` (Bellhop's 'S'). The overall sign
``-1`` is Bellhop's (its ``ScalePressure``), so the pressure written to a ``.shd`` matches Bellhop's.

Pure and jit-compiled; forward-mode differentiable w.r.t. the environment's array leaves, the source
depth and the receiver positions (the fan is traced with a ``while_loop``: use ``jax.jvp``/``jacfwd``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.cache import persistent_jit
from acoustix.environment import ssp as _ssp
from acoustix.environment.environment import Environment
from acoustix.rays.trace import _arcs, trace_sampled

BEAMS = ("hat", "gaussian")
COHERENCE = ("coherent", "incoherent", "semicoherent")

# Bellhop's Gaussian beam window (beams are cut at exp(-BEAM_WINDOW^2 / 2)).
BEAM_WINDOW = 4.0


@dataclass(frozen=True)
class FieldSettings:
    """How a fan becomes a field (all static).

    beam: 'hat' (Bellhop 'G', geometric hat beams in Cartesian coordinates) or 'gaussian' ('B').
    coherence: 'coherent' ('C'), 'incoherent' ('I') or 'semicoherent' ('S').
    min_boundary_amplitude: rays stop once their product of |R| drops below this (Bellhop: 0.005).
    ray_chunk: rays traced per loop (each chunk's loop ends when its rays are done; knot memory
        ``n_steps x ray_chunk`` states). None (default): the largest power of two up to 512 that keeps
        the knots of one chunk within about 2 M states.
    order: 4 (RK4) or 2 (midpoint) ray integration.
    sum_dtype: 'float32' (default) or 'float64': the precision of the beam sums. The per-sample terms
        (ray positions, delays, phases reduced modulo 2 pi) are computed in the input precision; only
        the beam weights and their sum over the receivers use ``sum_dtype``. float32 changes TL by
        about 1e-5 dB (relative rounding ~1e-7 per term) and halves the cost of the sums on a CPU;
        use 'float64' for finite-difference checks of derivatives.
    """

    beam: str = "hat"
    coherence: str = "coherent"
    min_boundary_amplitude: float = 0.005
    ray_chunk: int | None = None
    order: int = 4
    sum_dtype: str = "float32"

    def __post_init__(self):
        if self.beam not in BEAMS:
            raise ValueError(f"beam must be one of {BEAMS}, got {self.beam!r}")
        if self.coherence not in COHERENCE:
            raise ValueError(f"coherence must be one of {COHERENCE}, got {self.coherence!r}")
        if self.sum_dtype not in ("float32", "float64"):
            raise ValueError(f"sum_dtype must be 'float32' or 'float64', got {self.sum_dtype!r}")


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PressureField:
    """A field on a rectilinear receiver grid.

    pressure: complex [n_depths, n_ranges] (Bellhop's sign convention; the reference ``|p| = 1/R``
    at 1 m for a point source in free space); depths_m [n_depths]; ranges_m [n_ranges];
    source_depth_m: scalar; frequency_hz: scalar. ``tl_db`` is ``-20 log10 |p|``.
    """

    pressure: jnp.ndarray
    depths_m: jnp.ndarray
    ranges_m: jnp.ndarray
    source_depth_m: jnp.ndarray
    frequency_hz: jnp.ndarray

    @property
    def tl_db(self):
        """Transmission loss (dB re 1 m) [n_depths, n_ranges]; +inf where the field is zero."""
        a = jnp.abs(self.pressure)
        return jnp.where(a > 0, -20.0 * jnp.log10(jnp.where(a > 0, a, 1.0)), jnp.inf)



# The sample fields the beam sums read (flattened over rays x ranges).
_SAMPLE_FIELDS = ("depth_m", "xi", "zeta", "time_s", "q", "p", "length_m", "n_caustic", "log_amp", "phase_rad", "active")


def _ray_factors(env: Environment, settings: FieldSettings, source_depth_m, launch, source_level_db):
    """The amplitude factors of each ray [n_rays]: ``sqrt|cos theta0|`` (point source), times the source
    level's gain, times the Lloyd-mirror pattern ``sqrt(2) |sin(k z_s sin theta0)|`` (semi-coherent)."""
    f = jnp.sqrt(jnp.abs(jnp.cos(launch)))
    if settings.coherence == "semicoherent":
        c_s = _ssp.sound_speed(env.ssp, source_depth_m)
        omega = 2.0 * jnp.pi * env.frequency_hz
        f = f * jnp.sqrt(2.0) * jnp.abs(jnp.sin(omega / c_s * source_depth_m * jnp.sin(launch)))
    if source_level_db is not None:
        f = f * 10.0 ** (jnp.asarray(source_level_db, launch.dtype) / 20.0)
    return f


def _directions(s):
    """``(c, t_r, t_z, c p)`` of samples ``s`` (dict of arrays): c from the ray's own slowness (eikonal
    ``|(xi, zeta)| = 1/c``), so the tangent ``(c xi, c zeta)`` is exactly unit and a million samples
    need no sound-speed table lookup."""
    c = jax.lax.rsqrt(s["xi"] * s["xi"] + s["zeta"] * s["zeta"])
    return c, c * s["xi"], c * s["zeta"], c * s["p"]


def _sample_terms(env: Environment, source_depth_m, s, ray_factor, range_m):
    """The per-sample terms of the beam sums (dict of [n]) from samples ``s`` (dict of [n] arrays,
    :data:`_SAMPLE_FIELDS`), each sample's ray factor (:func:`_ray_factors`) and range [n]."""
    omega = 2.0 * jnp.pi * env.frequency_hz
    c_s = _ssp.sound_speed(env.ssp, source_depth_m)
    c, t_r, t_z, cp = _directions(s)
    # boundary losses and volume attenuation in one exponential: exp(ln|R| - alpha L ln(10) / 20000)
    amp = jnp.exp(s["log_amp"] - (env.absorption_db_per_km * (np.log(10.0) / 20000.0)) * s["length_m"])
    amp = jnp.where(s["active"], amp * ray_factor * jnp.sqrt(c / (c_s * range_m)), 0.0)
    # reduced modulo 2 pi by floor (jnp.mod's floating remainder is a scalar library call per value)
    phase = s["phase_rad"] + 0.5 * jnp.pi * s["n_caustic"] - omega * s["time_s"]
    phase = phase - (2.0 * jnp.pi) * jnp.floor(phase * (1.0 / (2.0 * jnp.pi)))
    return dict(depth=s["depth_m"], c=c, t_r=t_r, t_z=t_z, q=s["q"], cp=cp, amp=amp, phase=phase, tau=s["time_s"])


def _reach_m(env: Environment, settings: FieldSettings, d_alpha, t, positive):
    """Largest receiver depth offset |z_r - z| (m) a sample's beam reaches ([n]; inf for steep rays;
    -1 where not ``positive``, a sample without amplitude).

    Hat: ``|dz| cos < (|q| + |dz| |sin c p|) d_alpha``; Gaussian: the same with ``4 sigma``.
    """
    cos = jnp.abs(t["t_r"])
    grow = jnp.abs(t["t_z"] * t["cp"]) * d_alpha
    k = 1.0 if settings.beam == "hat" else BEAM_WINDOW
    den = cos - k * grow
    reach = jnp.where(den > 0, k * jnp.abs(t["q"]) * d_alpha / jnp.where(den > 0, den, 1.0), jnp.inf)
    if settings.beam == "gaussian":
        lam = t["c"] / env.frequency_hz
        floor = jnp.minimum(0.2 * env.frequency_hz * t["tau"], jnp.pi * lam)
        reach = jnp.maximum(reach, BEAM_WINDOW * floor / jnp.maximum(cos, 1e-300))
    return jnp.where(positive, reach * (1.0 + 1e-6) + 1e-9, -1.0)


def _cos_sin(x):
    """``(cos x, sin x)`` elementwise. In float32, by range reduction to [-pi, pi] and Taylor series of
    the half angle to degree 12/13 (truncation < 6e-8, about float32's rounding), then the double-angle
    formulas: plain multiply-adds that vectorise, where XLA's CPU sin/cos cost ~20 ns a value (beam sums
    evaluate millions). In float64, jnp.cos/jnp.sin."""
    if x.dtype != jnp.float32:
        return jnp.cos(x), jnp.sin(x)
    two_pi = np.float32(2.0 * np.pi)
    h = 0.5 * (x - two_pi * jnp.round(x * np.float32(1.0 / (2.0 * np.pi))))  # [-pi/2, pi/2]
    h2 = h * h
    s = h * (1.0 + h2 * (-1.0 / 6 + h2 * (1.0 / 120 + h2 * (-1.0 / 5040 + h2 * (1.0 / 362880 + h2 * (-1.0 / 39916800 + h2 / 6227020800.0))))))
    c = 1.0 + h2 * (-0.5 + h2 * (1.0 / 24 + h2 * (-1.0 / 720 + h2 * (1.0 / 40320 + h2 * (-1.0 / 3628800 + h2 / 479001600.0)))))
    return c * c - s * s, 2.0 * s * c


def _contributions(env: Environment, settings: FieldSettings, d_alpha, t, zr, use):
    """Beam contributions of samples ``t`` ([n] terms) at receiver depths ``zr`` [n, K] where ``use``:
    complex [n, K] (coherent) or power [n, K], in the precision of ``t``.

    The module docstring's weights, arranged for few operations per term (per-sample factors first; one
    square root and at most one division a term): with ``aq = |q_f|`` and ``w = aq d_alpha``,
    hat ``A0 W / sqrt(aq) = A0 max(0, 1 - n / w) / sqrt(aq)``; Gaussian
    ``A0 exp(-n^2 / (2 sigma^2)) (w / sigma) / sqrt(aq) = A0 d_alpha sqrt(aq) exp(-n^2 / (2 sigma^2)) / sigma``."""
    sdt = t["depth"].dtype
    freq = jnp.asarray(env.frequency_hz).astype(sdt)
    omega = 2.0 * jnp.pi * freq
    col = lambda k: t[k][:, None]  # noqa: E731
    coherent = settings.coherence == "coherent"
    dz = zr - col("depth")
    n = jnp.abs(dz * col("t_r"))
    ds = dz * col("t_z")
    qf = col("q") + ds * col("cp")
    aq = jnp.abs(qf)
    if settings.beam == "hat":
        live = use & (aq > 0)
        inv_q = 1.0 / jnp.where(live, aq, 1.0)
        w = jnp.maximum(1.0 - n * inv_q * (1.0 / d_alpha), 0.0)
        if coherent:
            amp = jnp.where(live, col("amp") * w * jnp.sqrt(inv_q), 0.0)
        else:
            # the beam's intensity |A|^2 weighted by W (not W^2), so the weights of neighbouring beams,
            # which sum to one, share the intensity (Bellhop's ApplyContribution)
            return jnp.where(live, col("amp") ** 2 * w * inv_q, 0.0)
    else:
        floor = jnp.minimum(0.2 * freq * col("tau"), (jnp.pi / freq) * col("c"))  # [n, 1]
        sigma = jnp.maximum(aq * d_alpha, floor)
        inv_s = 1.0 / jnp.where(sigma > 0, sigma, 1.0)
        x = n * inv_s
        g = jnp.exp(-0.5 * x * x) * inv_s
        live = use & (x < BEAM_WINDOW)
        if coherent:
            # (the root guarded, so a forward-mode derivative at a caustic, aq = 0, is not inf * 0)
            root = jnp.sqrt(jnp.where(aq > 0, aq, 1.0))
            amp = jnp.where(live & (aq > 0), (col("amp") * (d_alpha / jnp.sqrt(2.0 * jnp.pi))) * root * g, 0.0)
        else:
            # |A0 / sqrt(aq)|^2 / sqrt(2 pi) times W = d_alpha aq g: the square root and aq cancel
            return jnp.where(live, (col("amp") ** 2 * (d_alpha / jnp.sqrt(2.0 * jnp.pi))) * g, 0.0)
    # a caustic between the sample and the foot of the normal
    crossed = jnp.where(col("q") * qf < 0, jnp.where(ds > 0, 0.5 * jnp.pi, -0.5 * jnp.pi), 0.0)
    ph = col("phase") + crossed - ds * (omega / col("c"))
    cos, sin = _cos_sin(ph)
    return jax.lax.complex(amp * cos, amp * sin)


def _lossless(env: Environment) -> bool:
    """Whether ``env`` is known (host-side) to have no volume absorption: then the beams never read the
    samples' path length. False where the absorption is traced (under ``jit`` or ``jvp``: its derivative
    needs the length even at zero)."""
    a = env.absorption_db_per_km
    return not isinstance(a, jax.core.Tracer) and bool(np.all(np.asarray(a) == 0))


def _trace_samples(env, source_depth_m, launch, ranges_m, ds_m, n_steps, min_boundary_amplitude, ray_chunk, order,
                   path_length=True):
    """Trace the fan and sample it at the receiver ranges: (samples, unfinished rays). The samples are
    a dict of the :data:`_SAMPLE_FIELDS` [n_rays, n_r] (only those: XLA then drops the dense output of
    the tracer's other fields) and ``sample_range_m`` [n_r]. Samples a ray never reached (and ranges
    <= 0, which get zero pressure, as in Bellhop) are inactive. ``path_length`` (static) False: only for
    an environment without volume absorption (:func:`_lossless`): the samples' path length is not
    computed (zeros), which saves an arctan a sample in C-linear water."""
    pos = ranges_m > 0
    tiny = 1e-6 * jnp.maximum(jnp.max(ranges_m), 1.0)
    sample_r = jnp.where(pos, ranges_m, tiny)
    fan = trace_sampled(env, source_depth_m, launch, ds_m, n_steps, sample_r, stop_range_m=jnp.max(sample_r),
                        min_boundary_amplitude=min_boundary_amplitude, order=order, ray_chunk=ray_chunk, devices=1,
                        path_length=path_length)
    s = fan.samples
    # samples a ray never reached hold arbitrary numbers: make them harmless (their amplitude is zeroed)
    ok = s.active & pos[None, :]
    safe = {k: jnp.where(ok, getattr(s, k), 0) for k in _SAMPLE_FIELDS}
    safe.update(q=jnp.where(ok, s.q, 1.0), active=ok, sample_range_m=sample_r)
    unfinished = jnp.sum(fan.final.active & (fan.final.range_m < jnp.max(sample_r)))
    return safe, unfinished.astype(jnp.int32)


def _grid_index(z0, step, n, x, side):
    """``searchsorted`` of ``x`` in the uniform grid ``z0 + i step`` (i < n), by arithmetic (a rounded
    guess, then one correction each way against the computed grid depths): 7 times cheaper than a
    binary search over a million samples."""
    g = (x - z0) / step
    i = jnp.clip(jnp.ceil(g) if side == "left" else jnp.floor(g) + 1.0, 0, n).astype(jnp.int32)
    at = lambda k: z0 + k.astype(x.dtype) * step  # noqa: E731
    if side == "left":  # first i with z_i >= x
        i = jnp.where((i > 0) & (at(i - 1) >= x), i - 1, i)
        i = jnp.where((i < n) & (at(i) < x), i + 1, i)
    else:  # first i with z_i > x
        i = jnp.where((i > 0) & (at(i - 1) > x), i - 1, i)
        i = jnp.where((i < n) & (at(i) <= x), i + 1, i)
    return i


def _prepare(env, source_depth_m, launch, s, depths_m, source_level_db, *, settings, uniform=False):
    """The receiver-depth window each beam of samples ``s`` (:func:`_trace_samples`) reaches: (window
    start [n], window count [n], ray factors [n_rays] (:func:`_ray_factors`), launch-angle spacing),
    ``n = n_rays x n_r`` samples ray-major.
    Only what the windows need is computed here; the sums compute the other terms of the samples they
    take. ``uniform`` (static): the depths are evenly spaced (the windows are found by arithmetic, as
    :func:`_accumulate` computes the window depths)."""
    n_rays = launch.shape[0]
    d_alpha = jnp.abs(launch[-1] - launch[0]) / max(n_rays - 1, 1)
    ray_factor = _ray_factors(env, settings, source_depth_m, launch, source_level_db)
    flat = {k: s[k].reshape(-1) for k in ("depth_m", "xi", "zeta", "q", "p", "time_s")}
    c, t_r, t_z, cp = _directions(flat)
    t = dict(c=c, t_r=t_r, t_z=t_z, cp=cp, q=flat["q"], tau=flat["time_s"])
    positive = (s["active"] & (ray_factor > 0)[:, None]).reshape(-1)
    reach = _reach_m(env, settings, d_alpha, t, positive)
    depth = flat["depth_m"]
    if uniform:
        n_z = depths_m.shape[0]
        # the grid as _accumulate computes it (in the sum's precision)
        sdt = jnp.dtype(settings.sum_dtype) if depths_m.dtype == jnp.float64 else depths_m.dtype
        zs = depths_m.astype(sdt)
        z0, step = zs[0], (zs[-1] - zs[0]) / max(n_z - 1, 1)
        lo = _grid_index(z0, step, n_z, (depth - reach).astype(sdt), "left")
        hi = _grid_index(z0, step, n_z, (depth + reach).astype(sdt), "right")
    else:
        lo = jnp.searchsorted(depths_m, depth - reach, side="left").astype(jnp.int32)
        hi = jnp.searchsorted(depths_m, depth + reach, side="right").astype(jnp.int32)
    return lo, jnp.maximum(hi - lo, 0), ray_factor, d_alpha


# scatter of [n, window] rows into acc [n_r, n_z + pad] at (range index, first depth)
_ROW_SLICES = jax.lax.ScatterDimensionNumbers(update_window_dims=(1,), inserted_window_dims=(0,),
                                              scatter_dims_to_operand_dims=(0, 1))


def _accumulate(env, settings, smp, source_depth_m, ray_factor, lo, count, d_alpha, depths_m, plan, block_elems: int,
                uniform: bool = False, picks=None):
    """Sum every sample's beam (samples ``smp``, as :func:`_trace_samples` returns them) over the
    receiver depths it reaches: [n_r, n_z].

    ``plan`` (static) is a tuple of ``(window, size)`` buckets with increasing windows: bucket ``b``
    takes the (at most ``size``) samples whose beam covers more receiver depths than the previous
    bucket's window and at most its own (``picks``: their indices, each bucket's padded to its size with
    ``n`` and all concatenated, as :func:`_bucket_picks` finds them on the host; None: found here), and
    sums each over ``window`` depths from its first one (a scatter-add of [size, window] terms as one
    row slice per sample, ``block_elems`` terms per loop iteration). Inactive samples
    (``count == 0``) are in no bucket, so a bucket holds only the samples that contribute, and only
    their terms are computed (:func:`_sample_terms`, in the input precision; the beam terms are then
    evaluated in ``settings.sum_dtype``). ``uniform`` (static): the depths are evenly spaced, so a
    window's depths are computed, not gathered.
    """
    n_z = depths_m.shape[0]
    n_r = smp["sample_range_m"].shape[0]
    sdt = jnp.dtype(settings.sum_dtype) if depths_m.dtype == jnp.float64 else depths_m.dtype
    flat = {k: smp[k].reshape(-1) for k in _SAMPLE_FIELDS}
    sample_r = smp["sample_range_m"]
    coherent = settings.coherence == "coherent"
    pad_z = max((w for w, _ in plan), default=1)
    acc = jnp.zeros((n_r, n_z + pad_z), jnp.result_type(sdt, 1j) if coherent else sdt)  # columns past n_z: discarded
    zs = depths_m.astype(sdt)
    step = (zs[-1] - zs[0]) / max(n_z - 1, 1)
    d_alpha = jnp.asarray(d_alpha).astype(sdt)
    n = lo.shape[0]
    prev = off = 0
    for window, size in plan:
        if picks is None:
            (pick,) = jnp.nonzero((count > prev) & (count <= window), size=size, fill_value=n)
        else:
            pick = picks[off:off + size]
        prev, off = window, off + size
        g = jnp.minimum(pick, n - 1)
        ray, ridx = g // n_r, g % n_r
        tb = _sample_terms(env, source_depth_m, {kk: v[g] for kk, v in flat.items()}, ray_factor[ray], sample_r[ridx])
        tb = {kk: v.astype(sdt) for kk, v in tb.items()}
        tb["range_idx"] = ridx.astype(jnp.int32)
        lo_b, cnt_b = lo[g], jnp.where(pick < n, count[g], 0)
        rows = max(1, min(size, block_elems // window))
        n_it = -(-size // rows)
        pad = n_it * rows - size

        def split(a, pad=pad, n_it=n_it, rows=rows):
            a = jnp.concatenate([a, jnp.zeros((pad,), a.dtype)]) if pad else a
            return a.reshape(n_it, rows)

        k = jnp.arange(window, dtype=jnp.int32)

        def body(acc, blk, k=k):
            tk, lo_k, cnt_k = blk
            # samples without terms (padding, inactive) get harmless values: their terms are then finite
            # zeros, which the row slices add (an inactive sample's c = 1/|slowness| is inf)
            live = cnt_k > 0
            tk = {kk: (v if kk == "range_idx" else jnp.where(live, v, jnp.ones((), v.dtype))) for kk, v in tk.items()}
            idx = lo_k[:, None] + k[None, :]
            use = k[None, :] < cnt_k[:, None]
            idx = jnp.where(use, idx, n_z)
            if uniform:
                zr = zs[0] + (lo_k[:, None] + k[None, :]).astype(sdt) * step
            else:
                zr = zs[jnp.minimum(idx, n_z - 1)]
            v = _contributions(env, settings, d_alpha, tk, zr, use)
            # one row slice per sample (a window-wide slice update: one scatter index per sample instead of
            # one per term); terms past a sample's count are zero, and the columns past n_z are discarded
            start = jnp.stack([tk["range_idx"], jnp.minimum(lo_k, n_z)], axis=1)
            return jax.lax.scatter_add(acc, start, v.astype(acc.dtype), _ROW_SLICES, indices_are_sorted=False,
                                       unique_indices=False, mode=jax.lax.GatherScatterMode.PROMISE_IN_BOUNDS), None

        acc, _ = jax.lax.scan(body, acc, ({kk: split(v) for kk, v in tb.items()}, split(lo_b), split(cnt_b)))
    return acc[:, :n_z]


# stored programs (acoustix.cache.persistent_jit): a later process loads them without tracing or lowering
_traced = persistent_jit(_trace_samples, static_argnames=("n_steps", "min_boundary_amplitude", "ray_chunk", "order", "path_length"))
_prepared = persistent_jit(_prepare, static_argnames=("settings", "uniform"))


@partial(persistent_jit, static_argnames=("settings", "plan", "block_elems", "uniform"))
def _summed(env, smp, lo, count, ray_factor, d_alpha, depths_m, ranges_m, source_depth_m, picks=None, *, settings, plan,
            block_elems, uniform=False):
    acc = _accumulate(env, settings, smp, source_depth_m, ray_factor, lo, count, d_alpha, depths_m, plan, block_elems, uniform,
                      picks)
    coherent = settings.coherence == "coherent"
    cdt = jnp.result_type(depths_m.dtype, 1j)
    p = -acc.astype(cdt) if coherent else -jnp.sqrt(acc.astype(depths_m.dtype)).astype(cdt)
    p = jnp.where((ranges_m > 0)[:, None], p, 0.0).T
    return PressureField(p, depths_m, ranges_m, jnp.asarray(source_depth_m, depths_m.dtype), env.frequency_hz)


def _round_size(n: int) -> int:
    """``n`` rounded up to one of few sizes (eighths of a power of two, at least 256): bounded padding
    (< 12.5 %) and few compiled shapes."""
    if n <= 256:
        return 256
    step = 1 << max((n - 1).bit_length() - 3, 0)
    return -(-n // step) * step


def _plan(count: np.ndarray, n_z: int) -> tuple[tuple[int, int], ...]:
    """Buckets ``((window, size), ...)`` for :func:`_accumulate`: windows are powers of two and 1.5
    times powers of two (the last one ``n_z``), each sample goes to the smallest window that covers its beam, and a bucket that would
    hold few samples is merged into the next one (a bucket costs a loop of its own)."""
    windows = []
    w = 4
    while w < n_z:
        windows += [w, w + w // 2] if w + w // 2 < n_z else [w]
        w *= 2
    windows.append(n_z)
    counts = [int(np.sum((count > (windows[i - 1] if i else 0)) & (count <= w))) for i, w in enumerate(windows)]
    plan, carry = [], 0
    for i, (w, c) in enumerate(zip(windows, counts)):
        c += carry
        if c == 0:
            carry = 0
            continue
        last = i == len(windows) - 1
        # a bucket of its own costs a selection pass over every sample: keep one only if it holds at
        # least an eighth as many terms as there are samples, else merge it into the next window
        if not last and c * w < max(4096, count.size // 8):
            carry = c
            continue
        plan.append((w, _round_size(c)))
        carry = 0
    return tuple(plan)


def _bucket_picks(count: np.ndarray, plan: tuple[tuple[int, int], ...]) -> np.ndarray:
    """The samples of each bucket of ``plan`` (host-side): for every ``(window, size)`` the indices of
    the samples whose count is above the previous window and at most this one, padded to ``size`` with
    ``count.size`` (no sample), concatenated [sum of sizes] int32. (On the host because XLA:CPU's
    ``nonzero`` costs ~10 ms per bucket over 400 k samples, numpy's well under 1 ms.)"""
    n = count.size
    out = np.full(sum(size for _, size in plan), n, np.int32)
    prev = off = 0
    for window, size in plan:
        idx = np.flatnonzero((count > prev) & (count <= window))
        if idx.size > size:
            raise AssertionError(f"bucket ({window}, {size}) holds {idx.size} samples")
        out[off:off + idx.size] = idx
        prev, off = window, off + size
    return out


def trial_steps_for(env: Environment, source_depth_m: float, max_range_m: float, ds_m: float, max_angle_rad: float,
                    n_steps: int) -> int:
    """The first trial budget (``trial_steps``) of :func:`pressure_field` for a fan whose full budget
    is ``n_steps`` (host-side): twice the budget of a ray at ``min(max_angle_rad, 30 deg)``
    (:func:`acoustix.rays.trace.steps_for`) rounded up to a power of two, at least 256, at most
    ``n_steps``. That is what rays usually use (steep rays die after a few lossy bottom bounces);
    rays that outlive it are retraced with more steps."""
    import math

    from acoustix.rays.trace import steps_for

    moderate = steps_for(env, source_depth_m, max_range_m, ds_m, min(max_angle_rad, math.radians(30.0)))
    return min(max(256, 1 << (2 * moderate - 1).bit_length()), int(n_steps))


# The constant of :func:`smooth_step_m`'s rule (validated on the Bellhop TL references and held-out
# refracting cases: experiments/bench_tl.py, tl_step_* cases).
SMOOTH_STEP_FACTOR = 0.2


@jax.jit
def _profile_bend(ssp, depth_max_m):
    """(smallest c [m/s], largest |dc/dz| [1/s]) over 4097 depths from 0 to ``depth_max_m``."""
    z = jnp.linspace(0.0, depth_max_m, 4097)
    c, cz, _ = _ssp.evaluate(ssp, z)
    return jnp.min(c), jnp.max(jnp.abs(cz))


def smooth_step_m(env: Environment, max_range_m: float, factor: float = SMOOTH_STEP_FACTOR) -> float:
    """The longest tracer step (m) that keeps a TL field's phase error small, from how much the rays
    bend (host-side): ``factor * R * (lambda / (2 pi L))^(1/4)``, at most ``L``.

    ``R = c_min / max|dc/dz|`` is the smallest radius of curvature of a ray in the water column
    (a ray turns by ``|dc/dz| cos(theta) / c`` per metre), ``lambda = c_min / f`` the shortest
    wavelength and ``L = max_range_m`` the path length. RK4's travel-time error per step is
    ``~ ds (ds / R)^4 / c``; summed over ``L / ds`` steps the phase error ``omega L (ds / R)^4 / c``
    stays at a fixed small fraction of a radian for this step. Boundaries, sound-speed table nodes and
    bathymetry vertices are located exactly whatever the step, and receivers are sampled by dense
    output, so in an isovelocity ocean (``R`` infinite) one step may span the whole range.

    C-linear tables in float64 are traced along exact circular arcs (:func:`acoustix.rays.trace.step_rays`),
    with no step error at all: there the step is ``min(R, L)``, about the arc length over which the
    sharpest-bending ray turns a radian (the arc step's own cap, ``1 / |kappa| >= R``), so the step
    budget (:func:`acoustix.rays.trace.steps_for`, ``L / ds`` plus the events) counts those cuts.
    """
    import math

    depth_max = float(np.max(np.asarray(env.bathymetry.depth_m, float)))
    c_min, bend = (float(v) for v in _profile_bend(env.ssp, depth_max))
    length = max(float(max_range_m), 1e-3)
    if not bend > 0:
        return length
    radius = c_min / bend
    if _arcs(env, env.ssp.coef):
        return min(length, radius)
    lam = c_min / max(float(env.frequency_hz), 1e-12)
    return min(length, factor * radius * (lam / (2.0 * math.pi * length)) ** 0.25)


def _chunk_for(n_steps: int, n_rays: int) -> int:
    """Rays per tracing chunk: a power of two up to 512, knots of one chunk within ~2 M states."""
    c = 512
    while c > 16 and c * (n_steps + 1) > (1 << 21):
        c //= 2
    return min(c, n_rays)


def pressure_field(env: Environment, source_depth_m, launch_angles_rad, depths_m, ranges_m, ds_m, *, n_steps: int,
                   settings: FieldSettings = FieldSettings(), source_level_db=None, window: int | None = None,
                   n_wide: int | None = None, trial_steps: int | None = None, block_elems: int = 1 << 19) -> PressureField:
    """The field of a point source at range 0 on the grid ``depths_m x ranges_m``.

    Args:
        env: the :class:`~acoustix.environment.Environment` (its ``frequency_hz`` is the frequency).
        source_depth_m: scalar source depth (m).
        launch_angles_rad: [n_rays] evenly spaced launch angles (rad from horizontal, + down); their
            spacing is the beams' angular width.
        depths_m: [n_z] increasing receiver depths (m). ranges_m: [n_r] increasing receiver ranges (m);
            ranges <= 0 get zero pressure (as in Bellhop).
        ds_m: arc-length step of the tracer (m). n_steps: static step budget
            (:func:`~acoustix.rays.trace.steps_for`); rays still travelling when it runs out stop there.
        settings: static :class:`FieldSettings` (beam type, coherence, ray stopping, precision, memory).
        source_level_db: optional [n_rays] source beam pattern in dB at the launch angles (Bellhop's
            ``.sbp``), added to every beam's level.
        window, n_wide: static work plan: each beam sample is summed over ``window`` receiver depths,
            and the ``n_wide`` samples whose beam spans more depths (steep rays) over all depths. None
            (default): chosen from this call's beams (a few small device-to-host reads between compiled
            programs). Give both to compile the whole field as one program (e.g. inside ``jax.jacfwd``);
            samples whose beam spans more than ``window`` depths beyond the first ``n_wide`` are then left out.
        trial_steps: with the plan chosen here (``window``/``n_wide`` None), trace first with this
            smaller budget and again with four times as many steps (up to ``n_steps``) only while some ray
            is still travelling at its end. A ray's loop ends when it is done, so a budget larger than
            the rays need costs only knot memory; the trial keeps that memory small (a budget for the
            steepest launch angle is often 50 times what rays that die at the bottom use).
        block_elems: beam terms evaluated per loop iteration (bounds memory).

    Returns:
        :class:`PressureField` with ``pressure`` [n_z, n_r]. Forward-mode differentiable (``jax.jvp``)
        w.r.t. the environment's array leaves, the source depth and the receiver positions.
    """
    launch = jnp.asarray(launch_angles_rad)
    dt = launch.dtype
    depths_m = jnp.asarray(depths_m, dt)
    ranges_m = jnp.asarray(ranges_m, dt)
    ds_m = jnp.asarray(ds_m, dt)
    n_rays = int(launch.shape[0])
    if window is None or n_wide is None:
        lossless = _lossless(env)
        budget = n_steps if trial_steps is None else max(1, min(int(trial_steps), n_steps))
        while True:
            chunk = settings.ray_chunk or _chunk_for(budget, n_rays)
            smp, unfinished = _traced(env, source_depth_m, launch, ranges_m, ds_m, n_steps=budget,
                                      min_boundary_amplitude=settings.min_boundary_amplitude, ray_chunk=chunk,
                                      order=settings.order, path_length=not lossless)
            if budget >= n_steps or int(unfinished) == 0:
                break
            budget = min(4 * budget, n_steps)
        z = np.asarray(depths_m, float)
        gaps = np.diff(z)
        uniform = z.size > 1 and bool(np.all(np.abs(gaps - gaps.mean()) <= 1e-6 * max(abs(gaps.mean()), 1e-300)))
        lo, count, ray_factor, d_alpha = _prepared(env, source_depth_m, launch, smp, depths_m, source_level_db,
                                                   settings=settings, uniform=uniform)
        cnt = np.asarray(count)
        plan = _plan(cnt, int(depths_m.shape[0]))
        return _summed(env, smp, lo, count, ray_factor, d_alpha, depths_m, ranges_m, source_depth_m,
                       jnp.asarray(_bucket_picks(cnt, plan)), settings=settings, plan=plan, block_elems=block_elems,
                       uniform=uniform)
    return _field_one_program(env, source_depth_m, launch, depths_m, ranges_m, ds_m, source_level_db, n_steps=n_steps,
                              settings=settings, window=window, n_wide=n_wide, block_elems=block_elems)


@partial(jax.jit, static_argnames=("n_steps", "settings", "window", "n_wide", "block_elems"))
def _field_one_program(env, source_depth_m, launch, depths_m, ranges_m, ds_m, source_level_db, *, n_steps, settings, window,
                       n_wide, block_elems):
    smp, _ = _trace_samples(env, source_depth_m, launch, ranges_m, ds_m, n_steps, settings.min_boundary_amplitude,
                            settings.ray_chunk or _chunk_for(n_steps, launch.shape[0]), settings.order)
    lo, count, ray_factor, d_alpha = _prepare(env, source_depth_m, launch, smp, depths_m, source_level_db, settings=settings)
    n_z = int(depths_m.shape[0])
    window = max(1, min(int(window), n_z))
    # static plan: every sample whose beam fits the window, then the n_wide first wider ones over every depth
    plan = ((window, int(count.shape[0])),) + (((n_z, int(n_wide)),) if n_wide and window < n_z else ())
    return _summed(env, smp, lo, count, ray_factor, d_alpha, depths_m, ranges_m, source_depth_m, settings=settings, plan=plan,
                   block_elems=block_elems)
