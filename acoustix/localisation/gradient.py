"""Gradient-refined localiser: a coarse grid over the search box, then robust Levenberg-Marquardt.

Given observed arrival delays ``d_i`` (since emission, or with an unknown emission time ``t0`` in
unsynchronised mode) and a differentiable delay model ``tau(r, z)`` (:mod:`acoustix.localisation.models`),
find the positions ``(r, z)`` whose predicted eigenray delays explain the observations:

1. **Coarse grid.** The model is evaluated on a regular (range, depth) grid; each observed delay is
   matched to the nearest predicted one (:mod:`~acoustix.localisation.association`) and the absolute
   mismatches, each capped, are summed. Unsynchronised, every pairing of one of the first two
   observations with a predicted path proposes an emission time and the best is kept per grid point.
   The ``n_starts`` best grid points at least ``start_separation_m`` apart seed step 2 (so both
   mirror-image basins of the thesis's fig. 7.5 are always explored).
2. **Robust Levenberg-Marquardt** on the residuals ``d_i - tau_a(i)(r, z) - t0`` with the association
   ``a(i)`` redone at every iteration and iteratively-reweighted Cauchy weights whose scale is annealed
   from ``anneal_start_s`` down to the inlier gate: far from the answer every peak pulls, near it a
   spurious peak weighs almost nothing (Marquardt 1963 damping on the diagonal, so the emission-time
   column (1) and the position columns (~1/c) need no hand scaling).
3. **Verdict.** Inliers are observations within ``gate_sigmas * sigma_s`` of their path, at most one per
   path. A start converges when its inliers over-determine the unknowns (at least unknowns + 1) and at
   most ``max_outliers`` observations are left unexplained. Distinct converged solutions are sorted by
   cost (the capped chi-square ``sum min((r_i/sigma)^2, gate^2)``); when a second one's cost is within
   ``ambiguity_cost_margin`` of the best (6.0: the 95 % point of chi-square with 2 degrees of freedom,
   a likelihood-ratio test on the two positions), the fix is flagged ambiguous.

Every step is a fixed-size array computation (``lax.scan`` over iterations, ``vmap`` over starts), so a
single fix is one jitted call and many fixes are a ``lax.map`` over it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.localisation.association import associate, unique_inliers
from acoustix.localisation.batching import map_in_batches
from acoustix.localisation.uncertainty import delay_jacobian, inv_small, position_covariance
from acoustix.precision import as_float_array

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SearchBox:
    """Where the receiver may be: a (range, depth) rectangle and its coarse start grid.

    ``n_range`` x ``n_depth`` grid points (static) span the rectangle, edges included.
    """

    range_min_m: jnp.ndarray
    range_max_m: jnp.ndarray
    depth_min_m: jnp.ndarray
    depth_max_m: jnp.ndarray
    n_range: int = dataclasses.field(default=61, metadata=_static)
    n_depth: int = dataclasses.field(default=21, metadata=_static)

    def grid(self):
        """Returns: range_m [n_depth * n_range], depth_m [n_depth * n_range] (depth-major)."""
        r = jnp.linspace(self.range_min_m, self.range_max_m, self.n_range)
        z = jnp.linspace(self.depth_min_m, self.depth_max_m, self.n_depth)
        zz, rr = jnp.meshgrid(z, r, indexing="ij")
        return rr.ravel(), zz.ravel()


def search_box(range_m: tuple[float, float], depth_m: tuple[float, float], step_m: float = 5.0) -> SearchBox:
    """A :class:`SearchBox` with a start grid of about ``step_m`` spacing."""
    (r0, r1), (z0, z1) = range_m, depth_m
    n_r = max(2, int(round((r1 - r0) / step_m)) + 1)
    n_z = max(2, int(round((z1 - z0) / step_m)) + 1)
    return SearchBox(*(as_float_array(v) for v in (r0, r1, z0, z1)), n_range=n_r, n_depth=n_z)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class GradientSettings:
    """Settings of the gradient localiser (array fields may be swept without recompiling).

    Attributes:
        n_starts, n_iterations, max_outliers: static counts.
        unsynchronised: static; estimate the emission time jointly with the position.
        sigma_s: assumed delay noise standard deviation; scales cost, gate and covariance.
        gate_sigmas: an observation within ``gate_sigmas * sigma_s`` of its path is an inlier.
        coarse_cap_s: cap of each observation's mismatch in the coarse-grid cost.
        anneal_start_s: first Cauchy scale of the reweighting (annealed down to the gate).
        start_separation_m: minimum distance between two coarse starts.
        merge_distance_m: refined solutions closer than this are one solution.
        ambiguity_cost_margin: a second solution within this cost of the best makes the fix ambiguous.
    """

    n_starts: int = dataclasses.field(default=4, metadata=_static)
    n_iterations: int = dataclasses.field(default=20, metadata=_static)
    max_outliers: int = dataclasses.field(default=1, metadata=_static)
    unsynchronised: bool = dataclasses.field(default=False, metadata=_static)
    sigma_s: jnp.ndarray | float = 1e-6
    gate_sigmas: jnp.ndarray | float = 5.0
    coarse_cap_s: jnp.ndarray | float = 5e-3
    anneal_start_s: jnp.ndarray | float = 2e-3
    start_separation_m: jnp.ndarray | float = 10.0
    merge_distance_m: jnp.ndarray | float = 0.5
    ambiguity_cost_margin: jnp.ndarray | float = 6.0


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class GradientFix:
    """Result of one fix; candidate arrays ``[2 * n_starts]``, best first (valid ones before the rest).

    Attributes:
        range_m, depth_m, emission_s: the candidates (emission_s is 0 when synchronised).
        cost: capped chi-square of each candidate.
        covariance_m2 [n_starts, 2, 2]: Gauss-Newton covariance of (range, depth) for ``sigma_s``.
        n_inliers [n_starts] int, n_observed [] int.
        valid [n_starts] bool: converged and distinct from every better candidate.
        converged [] bool: at least one valid candidate.
        ambiguous [] bool: a second valid candidate within ``ambiguity_cost_margin`` of the best.
    """

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    emission_s: jnp.ndarray
    cost: jnp.ndarray
    covariance_m2: jnp.ndarray
    n_inliers: jnp.ndarray
    n_observed: jnp.ndarray
    valid: jnp.ndarray
    converged: jnp.ndarray
    ambiguous: jnp.ndarray


def grid_predictions(model, box: SearchBox):
    """The model on the coarse grid (shared by every fix), traceable. Returns delay_s, valid
    [n_grid, n_paths]."""
    gr, gz = box.grid()
    return jax.vmap(model)(gr, gz)


def coarse_grid_predictions(model, box: SearchBox):
    """:func:`grid_predictions` for a concrete box, outside ``jit``: one batched call of the model's
    ``grid_delays`` when it has one (a ray-traced model then traces one fan for the whole grid
    rather than an eigenray search per grid point), else the vmapped model.

    Returns:
        delay_s, valid [n_depth * n_range, n_paths] (depth-major, as :meth:`SearchBox.grid`).
    """

    if hasattr(model, "grid_delays"):
        r = np.linspace(float(box.range_min_m), float(box.range_max_m), box.n_range)
        z = np.linspace(float(box.depth_min_m), float(box.depth_max_m), box.n_depth)
        return model.grid_delays(r, z)
    return jax.jit(grid_predictions)(model, box)


def _coarse_starts(model, box: SearchBox, st: GradientSettings, observed_s, observed_mask, grid_pred=None):
    """The ``n_starts`` best separated grid points. Returns range_m, depth_m, emission_s [n_starts]."""
    gr, gz = box.grid()
    pred, valid = grid_predictions(model, box) if grid_pred is None else grid_pred  # [G, n_paths]
    big = jnp.asarray(1e3, dtype=pred.dtype)
    if st.unsynchronised:
        # Emission-time proposals: each of the first two observations paired with each path.
        first = jnp.argsort(jnp.where(observed_mask, observed_s, jnp.inf))[:2]
        anchor = observed_s[first]  # [2]
        t0 = (anchor[None, :, None] - pred[:, None, :]).reshape(pred.shape[0], -1)  # [G, C]
        t0_ok = (observed_mask[first][None, :, None] & valid[:, None, :]).reshape(t0.shape)
        res = observed_s[None, None, :, None] - pred[:, None, None, :] - t0[:, :, None, None]  # [G, C, I, J]
        res = jnp.where(valid[:, None, None, :], jnp.abs(res), big)
        mis = jnp.minimum(jnp.min(res, axis=-1), st.coarse_cap_s)  # [G, C, I]
        cost_c = jnp.sum(jnp.where(observed_mask, mis, 0.0), axis=-1)
        cost_c = jnp.where(t0_ok, cost_c, jnp.inf)
        best = jnp.argmin(cost_c, axis=1)
        cost = jnp.take_along_axis(cost_c, best[:, None], axis=1)[:, 0]
        emission = jnp.take_along_axis(t0, best[:, None], axis=1)[:, 0]
    else:
        res = jnp.where(valid[:, None, :], jnp.abs(observed_s[None, :, None] - pred[:, None, :]), big)
        mis = jnp.minimum(jnp.min(res, axis=-1), st.coarse_cap_s)  # [G, I]
        cost = jnp.sum(jnp.where(observed_mask, mis, 0.0), axis=-1)
        emission = jnp.zeros_like(cost)

    def pick(c, _):
        k = jnp.argmin(c)
        near = (gr - gr[k]) ** 2 + (gz - gz[k]) ** 2 < st.start_separation_m**2
        return jnp.where(near, jnp.inf, c), (gr[k], gz[k], emission[k])

    _, (r0, z0, e0) = jax.lax.scan(pick, cost, None, length=st.n_starts)
    return r0, z0, e0


def _refine(model, box: SearchBox, st: GradientSettings, observed_s, observed_mask, theta0):
    """Robust LM from ``theta0 = (range, depth, emission)``.

    Each iteration evaluates the model (delays and Jacobian) once, at the trial point: the trial is
    accepted if its robust cost is no worse than the current point's (both at the same Cauchy scale),
    and the next trial is the damped Gauss-Newton step from whichever point was kept. Iteration 0
    evaluates the start, so ``n_iterations`` steps take ``n_iterations + 1`` evaluations (one model
    instance in the compiled loop, where a separate cost evaluation would add a second).

    Returns:
        theta [3] and the model at it: delay_s, valid [n_paths], jacobian [n_paths, 2].
    """
    gate_s = st.gate_sigmas * st.sigma_s
    lo = jnp.stack([box.range_min_m, box.depth_min_m, -jnp.inf])
    hi = jnp.stack([box.range_max_m, box.depth_max_m, jnp.inf])
    # Geometric annealing over the first two thirds of the iterations, then hold at the gate.
    n_anneal = max(1, (2 * st.n_iterations) // 3)
    ratio = jnp.maximum(gate_s, 1e-12) / st.anneal_start_s
    steps = jnp.minimum(jnp.arange(st.n_iterations) / n_anneal, 1.0)
    scales = jnp.maximum(st.anneal_start_s * ratio**steps, gate_s)
    # step i is proposed with weights at scales[i] and judged at scales[i] one iteration later
    judge = jnp.concatenate([scales[:1], scales])
    propose = jnp.concatenate([scales, scales[-1:]])

    def robust_cost(res, s):
        return jnp.sum(jnp.where(observed_mask, s**2 * jnp.log1p((res / s) ** 2), 0.0))

    def step(carry, scale):
        (theta, pred, valid, jac), trial, lam, first = carry
        s_judge, s_step = scale
        t_pred, t_valid, t_jac = delay_jacobian(model, trial[0], trial[1])
        _, t_res = associate(observed_s, t_pred, t_valid, trial[2])
        _, res = associate(observed_s, pred, valid, theta[2])
        c_new = robust_cost(t_res, s_judge)
        c_old = jnp.where(first, jnp.inf, robust_cost(res, s_judge))
        accept = jnp.isfinite(c_new) & (c_new <= c_old) & jnp.all(jnp.isfinite(trial))
        keep = lambda a, b: jnp.where(accept, a, b)  # noqa: E731
        theta, pred, valid, jac = keep(trial, theta), keep(t_pred, pred), keep(t_valid, valid), keep(t_jac, jac)
        lam = jnp.where(first, lam, jnp.clip(jnp.where(accept, lam / 3.0, lam * 4.0), 1e-9, 1e9))
        # the damped Gauss-Newton step from the kept point
        path, res = associate(observed_s, pred, valid, theta[2])
        J = jac[path]  # [n_obs, 2]: d tau / d (r, z) of the matched path
        if st.unsynchronised:
            J = jnp.concatenate([J, jnp.ones_like(J[:, :1])], axis=1)
        w = jnp.where(observed_mask, 1.0 / (1.0 + (res / s_step) ** 2), 0.0)
        A = J.T @ (w[:, None] * J)
        g = J.T @ (w * res)
        dA = jnp.diag(A)
        A_damped = A + jnp.diag(lam * dA + 1e-12 * jnp.max(dA) + 1e-300)
        # Jacobi-scaled closed-form solve: the columns differ by orders of magnitude (see above)
        sc = 1.0 / jnp.sqrt(jnp.diag(A_damped))
        delta = sc * (inv_small(A_damped * sc[:, None] * sc[None, :]) @ (sc * g))
        if not st.unsynchronised:
            delta = jnp.concatenate([delta, jnp.zeros((1,), delta.dtype)])
        trial = jnp.clip(theta + delta, lo, hi)
        return ((theta, pred, valid, jac), trial, lam, jnp.asarray(False)), None

    n_paths = model.n_paths
    dt = theta0.dtype
    init_point = (theta0, jnp.zeros(n_paths, dt), jnp.zeros(n_paths, bool), jnp.zeros((n_paths, 2), dt))
    init = (init_point, theta0, jnp.asarray(1e-3, dtype=dt), jnp.asarray(True))
    (point, _, _, _), _ = jax.lax.scan(step, init, (judge, propose))
    return point


# Rounds of Levenberg-Marquardt on a model's local travel-time field (a model with ``local_field``):
# the field is expanded at the start, LM runs on it, and the field is expanded again at the result.
# The first round brings a coarse start (a few metres off) to within millimetres where the field's
# third-order error is negligible; the second one's field is exact there.
FIELD_ROUNDS = 2


def _refine_start(model, box: SearchBox, st: GradientSettings, observed_s, observed_mask, theta0):
    """:func:`_refine` from one start; for a model with a ``local_field(range_m, depth_m)`` (e.g.
    :class:`~acoustix.localisation.models.ShootingDelayModel`), :data:`FIELD_ROUNDS` rounds of it on
    the field expanded at the round's start (a ``lax.scan``: the field's tracer is compiled once), so
    the model is traced once per round, not once per iteration."""
    field = getattr(model, "local_field", None)
    if field is None:
        return _refine(model, box, st, observed_s, observed_mask, theta0)

    def round_(theta, _):
        point = _refine(field(theta[0], theta[1]), box, st, observed_s, observed_mask, theta)
        return point[0], point

    _, points = jax.lax.scan(round_, theta0, None, length=FIELD_ROUNDS)
    return jax.tree_util.tree_map(lambda a: a[-1], points)


def _assess_at(st: GradientSettings, observed_s, observed_mask, theta, pred, valid, jac):
    """Cost, inlier count, covariance and convergence of one refined candidate, from the model's
    delays and Jacobian there."""
    gate_s = st.gate_sigmas * st.sigma_s
    path, res = associate(observed_s, pred, valid, theta[2])
    inlier = unique_inliers(path, res, observed_mask, gate_s)
    z2 = (res / st.sigma_s) ** 2
    cost = jnp.sum(jnp.where(observed_mask, jnp.where(inlier, z2, st.gate_sigmas**2), 0.0))
    n_in = jnp.sum(inlier).astype(jnp.int32)
    n_obs = jnp.sum(observed_mask)
    cov = position_covariance(jac[path], inlier.astype(jac.dtype), st.sigma_s, st.unsynchronised)
    n_params = 3 if st.unsynchronised else 2
    ok = (n_in >= n_params + 1) & (n_in >= n_obs - st.max_outliers) & jnp.all(jnp.isfinite(cov)) & jnp.all(jnp.isfinite(theta))
    return cost, n_in, cov, ok


def _assess(model, st: GradientSettings, observed_s, observed_mask, theta):
    """:func:`_assess_at` with the model evaluated at ``theta``."""
    pred, valid, jac = delay_jacobian(model, theta[0], theta[1])
    return _assess_at(st, observed_s, observed_mask, theta, pred, valid, jac)


def candidate_cost(model, st: GradientSettings, observed_s, observed_mask, range_m, depth_m, emission_s=0.0):
    """The gradient localiser's capped chi-square at one candidate (range_m, depth_m, emission_s),
    as it scores its own candidates (e.g. to rank another localiser's estimate). Returns a scalar."""
    theta = jnp.stack([jnp.asarray(range_m, dtype=float), jnp.asarray(depth_m, dtype=float), jnp.asarray(emission_s, dtype=float)])
    return _assess(model, st, jnp.asarray(observed_s, dtype=float), observed_mask, theta)[0]


def localise_one(model, box: SearchBox, st: GradientSettings, observed_s, observed_mask=None, grid_pred=None) -> GradientFix:
    """One fix from one set of observed delays.

    Args:
        model: a delay model (see :mod:`acoustix.localisation.models`).
        box: the search region.
        st: settings.
        observed_s [n_obs]: observed delays (since emission; any common offset when unsynchronised).
        observed_mask [n_obs] bool, optional: False for padding entries.
        grid_pred: optional :func:`grid_predictions` (computed here when absent).
    Returns:
        :class:`GradientFix` (candidate arrays of size ``2 * st.n_starts``).
    """
    observed_s = jnp.asarray(observed_s, dtype=float)
    if observed_mask is None:
        observed_mask = jnp.ones(observed_s.shape, dtype=bool)
    observed_mask = observed_mask & jnp.isfinite(observed_s)
    observed_s = jnp.where(observed_mask, observed_s, 0.0)
    r0, z0, e0 = _coarse_starts(model, box, st, observed_s, observed_mask, grid_pred)
    theta0 = jnp.stack([r0, z0, e0], axis=1)
    refine = jax.vmap(lambda t: _refine_start(model, box, st, observed_s, observed_mask, t))
    assess = jax.vmap(lambda t, p, v, j: _assess_at(st, observed_s, observed_mask, t, p, v, j))
    # Stage 2 (polish) restarts around stage 1's best candidate: two basins can share one coarse cell,
    # e.g. a receiver near the source depth zs, where (r, z) and (r, 2 zs - z) share the direct path
    # and swap the SB and BS paths, so the reflected point is a local minimum explaining all but one
    # delay. Both stages are one scan body, so it is compiled once.
    h = 0.5 * st.start_separation_m
    ring = jnp.asarray([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    ring = jnp.resize(ring, (st.n_starts, 3)) * h

    def stage(carry, i):
        theta_prev, cost_prev, n_in_prev, ok_prev = carry
        best = jnp.argmin(jnp.where(ok_prev, cost_prev, jnp.inf) + jnp.where(ok_prev, 0.0, 1e6 - n_in_prev))
        starts = jnp.where(i == 0, theta0, theta_prev[best][None, :] + ring)
        theta, pred, valid, jac = refine(starts)
        cost, n_in, cov, ok = assess(theta, pred, valid, jac)
        return (theta, cost, n_in, ok), (theta, cost, n_in, cov, ok)

    init = (theta0, jnp.zeros(st.n_starts, theta0.dtype), jnp.zeros(st.n_starts, jnp.int32), jnp.zeros(st.n_starts, bool))
    _, (theta, cost, n_in, cov, ok) = jax.lax.scan(stage, init, jnp.arange(2))
    theta, cost, n_in = theta.reshape(-1, 3), cost.reshape(-1), n_in.reshape(-1)
    cov, ok = cov.reshape(-1, 2, 2), ok.reshape(-1)
    order = jnp.argsort(jnp.where(ok, cost, jnp.inf) + jnp.where(ok, 0.0, 1.0) * jnp.arange(cost.shape[0]))
    theta, cost, n_in, cov, ok = theta[order], cost[order], n_in[order], cov[order], ok[order]
    # Keep a candidate only if no better kept one lies within merge distance.
    d2 = (theta[:, None, 0] - theta[None, :, 0]) ** 2 + (theta[:, None, 1] - theta[None, :, 1]) ** 2
    close = d2 < st.merge_distance_m**2
    keep = []
    for j in range(theta.shape[0]):
        dup = jnp.zeros((), bool)
        for i in range(j):
            dup = dup | (keep[i] & close[j, i])
        keep.append(ok[j] & ~dup)
    keep = jnp.stack(keep)
    # Valid candidates first, still in cost order.
    order2 = jnp.argsort(jnp.where(keep, 0, 1) * cost.shape[0] + jnp.arange(cost.shape[0]))
    theta, cost, n_in, cov, keep = theta[order2], cost[order2], n_in[order2], cov[order2], keep[order2]
    converged = keep[0]
    rivals = keep & (cost <= cost[0] + st.ambiguity_cost_margin)
    return GradientFix(
        range_m=theta[:, 0], depth_m=theta[:, 1], emission_s=theta[:, 2], cost=cost, covariance_m2=cov,
        n_inliers=n_in.astype(jnp.int32), n_observed=jnp.sum(observed_mask).astype(jnp.int32),
        valid=keep, converged=converged, ambiguous=converged & (jnp.sum(rivals) >= 2),
    )


localise_one_jit = jax.jit(localise_one)


def localise(model, observed_s, box: SearchBox, settings: GradientSettings | None = None, observed_mask=None) -> GradientFix:
    """One position fix from observed delays: :func:`localise_one`, compiled (the first call for a
    model type and shape compiles; later ones reuse it).

    Args:
        model: a delay model (:class:`~acoustix.localisation.models.ImageDelayModel`,
            :class:`~acoustix.localisation.models.EigenrayDelayModel` or any pytree with that call).
        observed_s [n_obs]: delays in s since emission (or with a common unknown offset when
            ``settings.unsynchronised``).
        box: :class:`SearchBox` (:func:`search_box`).
        settings: :class:`GradientSettings` (default: ``GradientSettings()``, 1 us noise).
        observed_mask [n_obs] bool, optional: False for padding.
    Returns:
        :class:`GradientFix`: ``range_m``, ``depth_m`` [2 * n_starts] best first, ``converged``, ...
    """
    st = GradientSettings() if settings is None else settings
    return localise_one_jit(model, box, st, jnp.asarray(observed_s, dtype=float), observed_mask)


@partial(jax.jit, static_argnames=("batch_size",))
def localise_batch(model, box: SearchBox, st: GradientSettings, observed_s, observed_mask, batch_size: int = 64,
                   grid_pred=None) -> GradientFix:
    """Many fixes: ``observed_s``, ``observed_mask`` [n_fixes, n_obs] -> :class:`GradientFix` with a
    leading ``n_fixes`` axis. ``lax.map`` in vmapped batches of ``batch_size`` bounds memory.
    ``grid_pred``: optional :func:`coarse_grid_predictions` (computed here when absent)."""

    if grid_pred is None:
        grid_pred = grid_predictions(model, box)
    return map_in_batches(lambda o, m: localise_one(model, box, st, o, m, grid_pred), observed_s, observed_mask, batch_size)
