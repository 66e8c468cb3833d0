"""Self-calibrating localisation: receiver positions, emission times and the ocean, estimated jointly.

Every other localiser here takes the environment as known. At sea a sound speed off by a few m/s or a
water depth off by a metre biases every fix by metres; but the multipath delays themselves carry
information about the ocean (each path samples the water column and the boundaries differently), so
the environment can be estimated together with the position through the differentiable delay model.

**Unknowns.** ``P`` pings (one or many receptions that share one environment): per ping the receiver
position ``(r_j, z_j)`` and, unsynchronised, its emission time ``t0_j``; shared, ``K`` environment
parameters ``p`` (an :class:`ImageParametrisation` of the image model: isovelocity sound speed, water
depth, source depth; or a :class:`ProfileParametrisation` of the ray-traced eigenray model:
low-order sound-speed-profile coefficients and the water depth). An optional Gaussian prior on ``p``
(``prior_std``, in the parameters' units; ``inf`` = none) adds what is known before the data.

**Solver.** The residuals ``d_ij - tau_a(ij)(r_j, z_j; p) - t0_j`` are minimised by the same robust
Levenberg-Marquardt as :mod:`acoustix.localisation.gradient` (nearest-path association redone every
iteration, Cauchy weights annealed down to the inlier gate, Marquardt damping, one model evaluation
per iteration), generalised to the joint unknowns. The normal equations have an arrow shape -- small
per-ping blocks ``U_j`` coupled only through the environment block ``V`` -- so each step is solved by
the Schur complement (e.g. Triggs et al. 2000, *Bundle adjustment -- a modern synthesis*, sec. 6.1):
``S = V - sum_j W_j^T U_j^-1 W_j`` (``K x K``), then each ping's ``3 x 3`` back-substitution. The cost of
a step is linear in the number of pings. This is why the solver is our own rather than optax's: a
Gauss-Newton step on a problem this small and this well-scaled (after Jacobi scaling) converges in a
handful of iterations, where a first-order or quasi-Newton method (optax.adam, optax.lbfgs) needs
hundreds of model evaluations, cannot use the arrow structure, and handles neither the re-association
nor the robust reweighting, which change the objective between iterations.

**Starts and mirrors.** One ping: the coarse grid of the nominal model proposes ``n_starts`` separated
starts (both mirror basins of the thesis's fig. 7.5), each refined jointly, then a polish stage restarts
around the best (as :func:`~acoustix.localisation.gradient.localise_one`). Many pings
(:func:`joint_localise_pings`): each ping's own single-ping joint fix starts the multi-ping fit; every
ping is then re-localised in the jointly estimated environment (where its residuals are back at the
noise level, so the gate and the mirror test work again) and the multi-ping fit is polished from there.

**Exact rivals and the prior.** One ping of the image model has discrete *exact* alternative solutions:
with the observed delays relabelled among the paths, another (range, depth, sound speed, water depth)
reproduces them to rounding (in the thesis box, e.g. a receiver at (140, 30) m in 1510 m/s, 101 m water
is matched exactly by (128.2, 33.0) m in 1382 m/s, 92.5 m water). Noise then picks one at random, and
more paths do not remove them. Their oceans are far from any plausible one, so a weak prior (tens of
m/s, metres) decides for the right one while moving a well-determined estimate by a negligible amount;
candidates compete on data plus prior chi-square, and a rival within ``ambiguity_cost_margin`` is
flagged (``ambiguous``) and returned (``alt_*``). Several pings at different positions share no rival
(each ping's rival ocean differs), so a multi-ping fit resolves them without a prior.

**Verdict.** As the gradient localiser, plus: the fit is *identifiable* only if the Fisher information
of all unknowns (:mod:`acoustix.localisation.identifiability`) has full numerical rank and a condition
number below ``max_condition``; otherwise the parameters cannot be separated by these delays, and the
fix is not converged (the caller reports which combination is unresolved, never a silently fitted value).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import bathymetry, ssp
from acoustix.localisation.association import associate, unique_inliers
from acoustix.localisation.batching import map_in_batches
from acoustix.localisation.gradient import GradientSettings, SearchBox, _coarse_starts, grid_predictions, localise_batch
from acoustix.localisation.identifiability import identifiability_of, schur_covariance
from acoustix.localisation.uncertainty import inv_small

_static = dict(static=True)

IMAGE_PARAMETERS = ("sound_speed", "water_depth", "source_depth")


# --------------------------------------------------------------------------------------------------
# Parametrisations: an environment vector p [K] -> a delay model


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ImageParametrisation:
    """The image model (:class:`~acoustix.localisation.models.ImageDelayModel`) with some of its
    environment fields unknown.

    Attributes:
        model: the nominal model (its values are the starting point and the prior mean).
        names: static; which fields are estimated, a subset of ``("sound_speed", "water_depth",
            "source_depth")`` in any order (``p`` follows it; units m/s, m, m).
        prior_std: [K] std of a Gaussian prior around the nominal values (``inf``: none).
    """

    model: object
    prior_std: jnp.ndarray
    names: tuple[str, ...] = dataclasses.field(default=("sound_speed", "water_depth"), metadata=_static)

    _FIELDS = {"sound_speed": "sound_speed_m_s", "water_depth": "water_depth_m", "source_depth": "source_depth_m"}

    def __post_init__(self):
        bad = [n for n in self.names if n not in self._FIELDS]
        if bad or len(set(self.names)) != len(self.names):
            raise ValueError(f"ImageParametrisation.names: expected distinct names from {IMAGE_PARAMETERS}, got {self.names!r}")

    @property
    def n_params(self) -> int:
        return len(self.names)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple({"sound_speed": "m/s"}.get(n, "m") for n in self.names)

    def nominal(self):
        """p [K] of the nominal model."""
        dt = jnp.result_type(float)
        return jnp.stack([jnp.asarray(getattr(self.model, self._FIELDS[n]), dt) for n in self.names]) if self.names else jnp.zeros(0, dt)

    def bounds(self):
        """(lower [K], upper [K]): +-10 % of the nominal values (a step never leaves them)."""
        p = self.nominal()
        return 0.9 * p, 1.1 * p

    def apply(self, p):
        """The delay model with the environment ``p`` [K]."""
        return dataclasses.replace(self.model, **{self._FIELDS[n]: p[i] for i, n in enumerate(self.names)})


def linear_profile_basis(depths_m, names=("ssp_offset", "ssp_gradient")) -> tuple[np.ndarray, tuple[str, ...], tuple[str, ...]]:
    """A low-order sound-speed perturbation on profile nodes: ``ssp_offset`` adds a constant (m/s),
    ``ssp_gradient`` adds ``g * (z - z_mid)`` (``g`` in 1/s, ``z_mid`` the middle of the nodes' span),
    ``ssp_curvature`` adds ``k * ((z - z_mid)^2 / h - h / 3)`` with ``h`` the half span (m/s per unit
    ``k``, zero mean over the span).

    Returns:
        basis [K, n_nodes], names [K], units [K].
    """
    z = np.asarray(depths_m, dtype=float)
    mid, half = 0.5 * (z[0] + z[-1]), 0.5 * (z[-1] - z[0])
    rows, units = [], []
    for n in names:
        if n == "ssp_offset":
            rows.append(np.ones_like(z)); units.append("m/s")
        elif n == "ssp_gradient":
            rows.append(z - mid); units.append("1/s")
        elif n == "ssp_curvature":
            rows.append((z - mid) ** 2 / half - half / 3.0); units.append("m/s")
        else:
            raise ValueError(f"linear_profile_basis: unknown term {n!r} (expected ssp_offset, ssp_gradient, ssp_curvature)")
    return np.stack(rows), tuple(names), tuple(units)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ProfileParametrisation:
    """The ray-traced eigenray model (:class:`~acoustix.localisation.models.EigenrayDelayModel`) with
    its sound-speed profile ``c(z) = c_nominal(z) + sum_k p_k basis_k(z)`` (tabulated on ``depths_m``
    with ``interpolation``) and, optionally, its flat water depth unknown.

    Attributes:
        model: nominal EigenrayDelayModel with ``jacobian="autodiff"`` (the environment must carry
            gradients; the slowness Jacobian stops them).
        nominal_speed_m_s [n_nodes]: c_nominal at the nodes; basis [K_ssp, n_nodes].
        prior_std [K]: Gaussian prior std per estimated parameter (``inf``: none).
        depths_m: static node depths (m, increasing); names, units: static, one per basis row, then
            ``"water_depth"`` (m) last when ``water_depth`` is estimated.
    """

    model: object
    nominal_speed_m_s: jnp.ndarray
    basis: jnp.ndarray
    prior_std: jnp.ndarray
    depths_m: tuple[float, ...] = dataclasses.field(default=(), metadata=_static)
    names: tuple[str, ...] = dataclasses.field(default=(), metadata=_static)
    units: tuple[str, ...] = dataclasses.field(default=(), metadata=_static)
    water_depth: bool = dataclasses.field(default=False, metadata=_static)
    interpolation: str = dataclasses.field(default="c-linear", metadata=_static)

    def __post_init__(self):
        if getattr(self.model, "jacobian", "autodiff") != "autodiff":
            raise ValueError("ProfileParametrisation: the eigenray model must use jacobian='autodiff' (the slowness Jacobian "
                             "carries no environment gradient)")

    @property
    def n_params(self) -> int:
        return len(self.names)

    def _flat_depth(self):
        return self.model.env.bathymetry.depth_m[0]

    def nominal(self):
        dt = jnp.result_type(float)
        p = jnp.zeros(self.basis.shape[0], dt)
        return jnp.concatenate([p, self._flat_depth()[None]]) if self.water_depth else p

    def bounds(self):
        """SSP coefficients +-50 m/s-equivalent, water depth +-10 %."""
        k = self.basis.shape[0]
        span = 50.0 / jnp.maximum(jnp.max(jnp.abs(self.basis), axis=1), 1e-12)
        lo, hi = -span, span
        if self.water_depth:
            d = self._flat_depth()
            lo, hi = jnp.concatenate([lo, 0.9 * d[None]]), jnp.concatenate([hi, 1.1 * d[None]])
        del k
        return lo, hi

    def apply(self, p):

        k = self.basis.shape[0]
        c = self.nominal_speed_m_s + p[:k] @ self.basis
        env = dataclasses.replace(self.model.env, ssp=ssp.tabulated(np.asarray(self.depths_m), c, self.interpolation))
        if self.water_depth:
            env = dataclasses.replace(env, bathymetry=bathymetry.flat(p[k]))
        return dataclasses.replace(self.model, env=env)


def image_parametrisation(model, names=("sound_speed", "water_depth"), prior_std=None) -> ImageParametrisation:
    """An :class:`ImageParametrisation`; ``prior_std`` [K] or None (no prior)."""
    names = tuple(names)
    # a concrete, strongly typed array either way (a weakly typed one would recompile every user)
    std = np.full(len(names), np.inf) if prior_std is None else np.asarray(prior_std, dtype=float)
    if std.shape != (len(names),):
        raise ValueError(f"image_parametrisation: expected {len(names)} prior stds (one per {names}), got {std.shape}")
    std = jnp.asarray(std, dtype=jnp.result_type(float))
    return ImageParametrisation(model=model, prior_std=std, names=names)


# --------------------------------------------------------------------------------------------------
# Results


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class JointFix:
    """A joint fix of ``P`` pings sharing one environment (``P = 1`` for a single ping).

    Attributes:
        range_m, depth_m, emission_s [P]: positions and emission times (0 when synchronised).
        environment [K]: the estimated parameters (order and units of the parametrisation).
        environment_covariance [K, K]: CRLB / Gauss-Newton covariance of the environment at the fix
            (positions marginalised); NaN when not identifiable.
        covariance_m2 [P, 2, 2]: position covariance with the environment unknown (marginalised).
        covariance_known_m2 [P, 2, 2]: position covariance were the environment known exactly.
        cost [P]: capped chi-square per ping; n_inliers, n_observed [P] int.
        converged [P] bool: the ping's delays are explained and the whole fit is identifiable.
        identifiable [] bool; rank [] int; condition_number []: of the Jacobi-scaled Fisher
            information of all ``P * n_pos + K`` unknowns (see :mod:`~acoustix.localisation.identifiability`).
        null_direction [P * n_pos + K]: the least-determined combination (unit vector in the scaled
            parameters, positions first ping by ping, then the environment).
        ambiguous [P] bool: a distinct second basin explains the ping's delays almost as well.
        alt_range_m, alt_depth_m, alt_cost [P]; alt_environment [K]: the best distinct rival basin
            (NaN where there is none); alt_cost includes the prior's chi-square.
        prior_cost []: the prior's chi-square ``sum ((p - p_nominal) / prior_std)^2`` at the fix.
    """

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    emission_s: jnp.ndarray
    environment: jnp.ndarray
    environment_covariance: jnp.ndarray
    covariance_m2: jnp.ndarray
    covariance_known_m2: jnp.ndarray
    cost: jnp.ndarray
    n_inliers: jnp.ndarray
    n_observed: jnp.ndarray
    converged: jnp.ndarray
    identifiable: jnp.ndarray
    rank: jnp.ndarray
    condition_number: jnp.ndarray
    null_direction: jnp.ndarray
    ambiguous: jnp.ndarray
    alt_range_m: jnp.ndarray
    alt_depth_m: jnp.ndarray
    alt_cost: jnp.ndarray
    alt_environment: jnp.ndarray
    prior_cost: jnp.ndarray


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class JointSettings:
    """Joint-estimation settings beyond :class:`~acoustix.localisation.gradient.GradientSettings`
    (which holds noise, gate, starts, iterations and the synchronisation).

    Attributes:
        max_condition: a Jacobi-scaled Fisher information worse conditioned than this is reported as
            not identifiable (its weakest combination cannot be resolved at any useful precision).
        rank_rtol: singular values below ``rank_rtol * largest`` count as zero.
        n_track_iterations: static; LM iterations of each multi-ping stage.
    """

    max_condition: jnp.ndarray = 1e10
    rank_rtol: jnp.ndarray = 1e-10
    n_track_iterations: int = dataclasses.field(default=12, metadata=_static)


# --------------------------------------------------------------------------------------------------
# The model with its joint Jacobian


def delays_and_joint_jacobian(param, p, range_m, depth_m):
    """Predicted delays of one ping and their Jacobian with respect to ``(range, depth, p)``.

    Returns:
        delay_s [n_paths], valid [n_paths] bool, jacobian [n_paths, 2 + K] (s/m, s/m, s per unit p).
    """

    def f(x):
        d, v = param.apply(x[2:])(x[0], x[1])
        return d, (d, v)

    x = jnp.concatenate([jnp.stack([jnp.asarray(range_m, dtype=p.dtype), jnp.asarray(depth_m, dtype=p.dtype)]), p])
    jac, (d, v) = jax.jacfwd(f, has_aux=True)(x)
    return d, v, jnp.where(v[:, None], jac, 0.0)


def _n_pos(st: GradientSettings) -> int:
    return 3 if st.unsynchronised else 2


def _rows(st, jac, path, p_dim):
    """Matched rows split into the ping's own columns [n_obs, n_pos] and the environment's [n_obs, K]."""
    J = jac[path]
    Jp = J[:, :2]
    if st.unsynchronised:
        Jp = jnp.concatenate([Jp, jnp.ones_like(Jp[:, :1])], axis=1)
    return Jp, J[:, 2:2 + p_dim]


def _schur_step(Jp, Je, w, res, lam, prior_info, prior_res):
    """One damped Gauss-Newton step of the arrow-shaped normal equations.

    Args:
        Jp [P, n, n_pos], Je [P, n, K], w, res [P, n]; lam []; prior_info [K] (1/std^2, 0 = none);
        prior_res [K] (prior mean - p).
    Returns:
        delta_pos [P, n_pos], delta_env [K].
    """
    U = jnp.einsum("pia,pi,pib->pab", Jp, w, Jp)
    Wm = jnp.einsum("pia,pi,pib->pab", Jp, w, Je)
    V = jnp.einsum("pia,pi,pib->ab", Je, w, Je) + jnp.diag(prior_info)
    gp = jnp.einsum("pia,pi,pi->pa", Jp, w, res)
    ge = jnp.einsum("pia,pi,pi->a", Je, w, res) + prior_info * prior_res
    dU = jnp.diagonal(U, axis1=1, axis2=2)
    dV = jnp.diag(V)
    tiny = 1e-300
    U = U + jax.vmap(jnp.diag)(lam * dU + 1e-12 * jnp.max(dU, axis=1, keepdims=True) + tiny)
    V = V + jnp.diag(lam * dV + 1e-12 * jnp.max(dV, initial=0.0) + tiny)
    # Jacobi scaling (the emission column is ~1, positions ~1/c, environment columns ~tau/c).
    su = 1.0 / jnp.sqrt(jnp.diagonal(U, axis1=1, axis2=2))  # [P, n_pos]
    sv = 1.0 / jnp.sqrt(jnp.diag(V))  # [K]
    Us = U * su[:, :, None] * su[:, None, :]
    Ws = Wm * su[:, :, None] * sv[None, None, :]
    Vs = V * sv[:, None] * sv[None, :]
    gps, ges = gp * su, ge * sv
    Ui = jax.vmap(inv_small)(Us)
    UiW = jnp.einsum("pab,pbk->pak", Ui, Ws)
    Uig = jnp.einsum("pab,pb->pa", Ui, gps)
    if Je.shape[-1]:
        S = Vs - jnp.einsum("pak,pal->kl", Ws, UiW)
        rhs = ges - jnp.einsum("pak,pa->k", Ws, Uig)
        # closed-form inverse for the usual few parameters (a LAPACK call per step costs more)
        de = (inv_small(S) @ rhs) if S.shape[0] <= 3 else jnp.linalg.solve(S, rhs)
    else:
        de = jnp.zeros(0, Jp.dtype)
    dp = Uig - jnp.einsum("pak,k->pa", UiW, de)
    return dp * su, de * sv


def _refine_joint(param, box: SearchBox, st: GradientSettings, observed_s, observed_mask, pos0, p0, n_iterations: int):
    """Robust joint LM from ``pos0 [P, 3]`` (range, depth, emission) and ``p0 [K]``.

    Mirrors :func:`acoustix.localisation.gradient._refine` (one model evaluation per iteration, at the
    trial point; accept when the total robust cost does not grow). Returns the kept point:
    pos [P, 3], p [K], and the model there: delay_s, valid [P, n_paths], jacobian [P, n_paths, 2 + K].
    """
    K = param.n_params
    gate_s = st.gate_sigmas * st.sigma_s
    p_lo, p_hi = param.bounds()
    lo = jnp.stack([box.range_min_m, box.depth_min_m, -jnp.inf])
    hi = jnp.stack([box.range_max_m, box.depth_max_m, jnp.inf])
    # The LM normal equations carry no 1/sigma^2: the prior's information enters scaled by sigma^2.
    prior_lm = jnp.where(jnp.isfinite(param.prior_std), st.sigma_s**2 / param.prior_std**2, 0.0)
    p_nom = param.nominal()
    n_anneal = max(1, (2 * n_iterations) // 3)
    ratio = jnp.maximum(gate_s, 1e-12) / st.anneal_start_s
    steps = jnp.minimum(jnp.arange(n_iterations) / n_anneal, 1.0)
    scales = jnp.maximum(st.anneal_start_s * ratio**steps, gate_s)
    judge = jnp.concatenate([scales[:1], scales])
    propose = jnp.concatenate([scales, scales[-1:]])
    evaluate = jax.vmap(delays_and_joint_jacobian, in_axes=(None, None, 0, 0))

    def robust_cost(res, p, s):
        data = jnp.sum(jnp.where(observed_mask, s**2 * jnp.log1p((res / s) ** 2), 0.0))
        return data + jnp.sum(prior_lm * (p - p_nom) ** 2)

    def residuals(pos, pred, valid):
        return jax.vmap(associate)(observed_s, pred, valid, pos[:, 2])

    def step(carry, scale):
        (pos, p, pred, valid, jac), (t_pos, t_p), lam, first = carry
        s_judge, s_step = scale
        t_pred, t_valid, t_jac = evaluate(param, t_p, t_pos[:, 0], t_pos[:, 1])
        _, t_res = residuals(t_pos, t_pred, t_valid)
        _, res = residuals(pos, pred, valid)
        c_new = robust_cost(t_res, t_p, s_judge)
        c_old = jnp.where(first, jnp.inf, robust_cost(res, p, s_judge))
        accept = jnp.isfinite(c_new) & (c_new <= c_old) & jnp.all(jnp.isfinite(t_pos)) & jnp.all(jnp.isfinite(t_p))
        keep = lambda a, b: jnp.where(accept, a, b)  # noqa: E731
        pos, p, pred, valid, jac = keep(t_pos, pos), keep(t_p, p), keep(t_pred, pred), keep(t_valid, valid), keep(t_jac, jac)
        lam = jnp.where(first, lam, jnp.clip(jnp.where(accept, lam / 3.0, lam * 4.0), 1e-9, 1e9))
        path, res = residuals(pos, pred, valid)
        Jp, Je = jax.vmap(lambda j, a: _rows(st, j, a, K))(jac, path)
        w = jnp.where(observed_mask, 1.0 / (1.0 + (res / s_step) ** 2), 0.0)
        d_pos, d_env = _schur_step(Jp, Je, w, res, lam, prior_lm, p_nom - p)
        if not st.unsynchronised:
            d_pos = jnp.concatenate([d_pos, jnp.zeros_like(d_pos[:, :1])], axis=1)
        t_pos = jnp.clip(pos + d_pos, lo, hi)
        t_p = jnp.clip(p + d_env, p_lo, p_hi)
        return ((pos, p, pred, valid, jac), (t_pos, t_p), lam, jnp.asarray(False)), None

    P = pos0.shape[0]
    n_paths = param.model.n_paths
    dt = pos0.dtype
    point = (pos0, p0, jnp.zeros((P, n_paths), dt), jnp.zeros((P, n_paths), bool), jnp.zeros((P, n_paths, 2 + K), dt))
    init = (point, (pos0, p0), jnp.asarray(1e-3, dt), jnp.asarray(True))
    (point, _, _, _), _ = jax.lax.scan(step, init, (judge, propose))
    return point


def _assess_joint(param, st: GradientSettings, js: JointSettings, observed_s, observed_mask, pos, p, pred, valid, jac,
                  full: bool = True):
    """Cost, inliers, covariances and identifiability of a joint point (model already evaluated).
    ``full=False`` (static) skips the eigen-decomposition (candidates are ranked without it; the
    chosen one is assessed in full)."""
    K = param.n_params
    gate_s = st.gate_sigmas * st.sigma_s
    path, res = jax.vmap(associate)(observed_s, pred, valid, pos[:, 2])
    inlier = jax.vmap(unique_inliers, in_axes=(0, 0, 0, None))(path, res, observed_mask, gate_s)
    z2 = (res / st.sigma_s) ** 2
    cost = jnp.sum(jnp.where(observed_mask, jnp.where(inlier, z2, st.gate_sigmas**2), 0.0), axis=1)
    n_in = jnp.sum(inlier, axis=1).astype(jnp.int32)
    n_obs = jnp.sum(observed_mask, axis=1).astype(jnp.int32)
    Jp, Je = jax.vmap(lambda j, a: _rows(st, j, a, K))(jac, path)
    prior_info = jnp.where(jnp.isfinite(param.prior_std), 1.0 / param.prior_std**2, 0.0)
    wgt = inlier.astype(jac.dtype)
    pos_cov, known_cov, env_cov = schur_covariance(Jp, Je, wgt, st.sigma_s, prior_info)
    n_pos = _n_pos(st)
    P = pos.shape[0]
    if full:
        ident = identifiability_of(Jp, Je, wgt, st.sigma_s, prior_info, js.rank_rtol)
        identifiable = (ident.rank == P * n_pos + K) & (ident.condition_number < js.max_condition)
    else:
        ident, identifiable = None, jnp.all(jnp.isfinite(env_cov)) & jnp.all(jnp.isfinite(pos_cov))
    enough = jnp.sum(n_in) >= P * n_pos + K
    ping_ok = (n_in >= n_obs - st.max_outliers) & (n_in >= n_pos) & jnp.all(jnp.isfinite(pos), axis=1)
    ok = ping_ok & identifiable & enough & jnp.all(jnp.isfinite(p)) & jnp.all(jnp.isfinite(pos_cov[:, :2, :2]), axis=(1, 2))
    nan = jnp.asarray(jnp.nan, jac.dtype)
    env_cov = jnp.where(identifiable, env_cov, nan)
    pos_cov = jnp.where(identifiable, pos_cov[:, :2, :2], nan)
    prior_cost = jnp.sum(prior_info * (p - param.nominal()) ** 2)
    return cost, n_in, n_obs, pos_cov, known_cov[:, :2, :2], env_cov, ok, identifiable, ident, prior_cost


def _joint_fix(param, st, js, observed_s, observed_mask, pos, p, pred, valid, jac, ambiguous, alt=None):
    if alt is None:
        nan = jnp.full(pos.shape[0], jnp.nan, pos.dtype)
        alt = (nan, nan, nan, jnp.full(p.shape, jnp.nan, p.dtype))
    cost, n_in, n_obs, pos_cov, known_cov, env_cov, ok, identifiable, ident, prior_cost = _assess_joint(
        param, st, js, observed_s, observed_mask, pos, p, pred, valid, jac)
    return JointFix(range_m=pos[:, 0], depth_m=pos[:, 1], emission_s=pos[:, 2], environment=p, environment_covariance=env_cov,
                    covariance_m2=pos_cov, covariance_known_m2=known_cov, cost=cost, n_inliers=n_in, n_observed=n_obs, converged=ok,
                    identifiable=identifiable, rank=ident.rank, condition_number=ident.condition_number,
                    null_direction=ident.null_direction, ambiguous=ambiguous, alt_range_m=alt[0], alt_depth_m=alt[1],
                    alt_cost=alt[2], alt_environment=alt[3], prior_cost=prior_cost)


def _prepare(observed_s, observed_mask):
    observed_s = jnp.asarray(observed_s, dtype=float)
    if observed_mask is None:
        observed_mask = jnp.ones(observed_s.shape, dtype=bool)
    observed_mask = observed_mask & jnp.isfinite(observed_s)
    return jnp.where(observed_mask, observed_s, 0.0), observed_mask


# --------------------------------------------------------------------------------------------------
# One ping


def joint_localise_one(param, box: SearchBox, st: GradientSettings, js: JointSettings, observed_s, observed_mask=None,
                       grid_pred=None, p0=None) -> JointFix:
    """Joint fix of one ping: position (and emission time) with the environment.

    Args:
        param: an :class:`ImageParametrisation` or :class:`ProfileParametrisation`.
        box, st: search region and localiser settings (``st.unsynchronised`` adds the emission time).
        js: :class:`JointSettings`.
        observed_s [n_obs], observed_mask [n_obs] (optional): the ping's delays.
        grid_pred: optional coarse-grid predictions of the model at ``p0``
            (:func:`~acoustix.localisation.gradient.coarse_grid_predictions`).
        p0 [K]: environment the search starts from (default: the nominal one).
    Returns:
        :class:`JointFix` with ``P = 1`` (the best of the refined starts).
    """
    observed_s, observed_mask = _prepare(observed_s, observed_mask)
    p0 = param.nominal() if p0 is None else jnp.asarray(p0, dtype=observed_s.dtype)
    model0 = param.apply(p0)
    r0, z0, e0 = _coarse_starts(model0, box, st, observed_s, observed_mask, grid_pred)
    theta0 = jnp.stack([r0, z0, e0], axis=1)  # [n_starts, 3]
    obs1, mask1 = observed_s[None], observed_mask[None]

    def refine(t):
        return _refine_joint(param, box, st, obs1, mask1, t[None], p0, st.n_iterations)

    def assess(pos, p, pred, valid, jac):
        # candidates compete on data plus prior chi-square (the prior is what rules out the exact
        # rival solutions of a single ping, see the module docstring)
        c, n_in, _, _, _, _, ok, _, _, prior = _assess_joint(param, st, js, obs1, mask1, pos, p, pred, valid, jac, full=False)
        return c[0] + prior, n_in[0], ok[0]

    h = 0.5 * st.start_separation_m
    ring = jnp.resize(jnp.asarray([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]), (st.n_starts, 3)) * h

    def stage(carry, i):
        theta_prev, cost_prev, n_in_prev, ok_prev = carry
        best = jnp.argmin(jnp.where(ok_prev, cost_prev, jnp.inf) + jnp.where(ok_prev, 0.0, 1e6 - n_in_prev))
        starts = jnp.where(i == 0, theta0, theta_prev[best][None, :] + ring)
        pos, p, pred, valid, jac = jax.vmap(refine)(starts)
        cost, n_in, ok = jax.vmap(assess)(pos, p, pred, valid, jac)
        return (pos[:, 0], cost, n_in, ok), (pos, p, pred, valid, jac, cost, n_in, ok)

    init = (theta0, jnp.zeros(st.n_starts, theta0.dtype), jnp.zeros(st.n_starts, jnp.int32), jnp.zeros(st.n_starts, bool))
    _, (pos, p, pred, valid, jac, cost, n_in, ok) = jax.lax.scan(stage, init, jnp.arange(2))
    flat = lambda a: a.reshape(-1, *a.shape[2:])  # noqa: E731
    pos, p, pred, valid, jac, cost, n_in, ok = map(flat, (pos, p, pred, valid, jac, cost, n_in, ok))
    score = jnp.where(ok, cost, jnp.inf) + jnp.where(ok, 0.0, 1e6 - n_in)
    best = jnp.argmin(score)
    # a distinct converged rival (farther than merge distance) within the margin: ambiguous
    d2 = (pos[:, 0, 0] - pos[best, 0, 0]) ** 2 + (pos[:, 0, 1] - pos[best, 0, 1]) ** 2
    distinct = ok & (d2 > st.merge_distance_m**2)
    ambiguous = ok[best] & jnp.any(distinct & (cost <= cost[best] + st.ambiguity_cost_margin))
    k = jnp.argmin(jnp.where(distinct, cost, jnp.inf))
    has = jnp.any(distinct)
    na = lambda a: jnp.where(has, a, jnp.nan)  # noqa: E731
    alt = (na(pos[k, :, 0]), na(pos[k, :, 1]), na(cost[k][None]), na(p[k]))
    return _joint_fix(param, st, js, obs1, mask1, pos[best], p[best], pred[best], valid[best], jac[best], ambiguous[None], alt)


joint_localise_one_jit = jax.jit(joint_localise_one)


@partial(jax.jit, static_argnames=("batch_size",))
def joint_localise_batch(param, box: SearchBox, st: GradientSettings, js: JointSettings, observed_s, observed_mask,
                         batch_size: int = 32, grid_pred=None) -> JointFix:
    """Independent single-ping joint fixes (each with its own environment estimate): ``observed_s``,
    ``observed_mask`` [n_fixes, n_obs] -> :class:`JointFix` with a leading ``n_fixes`` axis (``P = 1``
    inside)."""

    if grid_pred is None:
        grid_pred = grid_predictions(param.apply(param.nominal()), box)
    return map_in_batches(lambda o, m: joint_localise_one(param, box, st, js, o, m, grid_pred), observed_s, observed_mask, batch_size)


# --------------------------------------------------------------------------------------------------
# Many pings, one environment


def joint_refine_pings(param, box: SearchBox, st: GradientSettings, js: JointSettings, observed_s, observed_mask, pos0, p0) -> JointFix:
    """The multi-ping joint fit from given starts (no search): ``observed_s``, ``observed_mask``
    [P, n_obs], ``pos0`` [P, 3] (range, depth, emission), ``p0`` [K]. Returns :class:`JointFix`."""
    observed_s, observed_mask = _prepare(observed_s, observed_mask)
    pos, p, pred, valid, jac = _refine_joint(param, box, st, observed_s, observed_mask, jnp.asarray(pos0, observed_s.dtype),
                                            jnp.asarray(p0, observed_s.dtype), js.n_track_iterations)
    return _joint_fix(param, st, js, observed_s, observed_mask, pos, p, pred, valid, jac, jnp.zeros(pos.shape[0], bool))


def joint_localise_pings(param, box: SearchBox, st: GradientSettings, js: JointSettings, observed_s, observed_mask=None,
                         batch_size: int = 32, grid_pred=None, single: JointFix | None = None) -> JointFix:
    """Joint fix of ``P`` pings that share one environment (receptions along a track, or of several
    receivers): per-ping positions and emission times, one environment.

    1. Each ping alone: :func:`joint_localise_one` (its own environment estimate and basin).
    2. All pings together from those positions and the inverse-variance mean of the per-ping
       environments (or the nominal one where none converged).
    3. Each ping re-localised with the environment of step 2 fixed (its mirror basin re-decided at
       noise-level residuals), then the joint fit polished from there.

    Args:
        observed_s, observed_mask [P, n_obs]. grid_pred: coarse-grid predictions of the nominal model.
        single: step 1's :func:`joint_localise_batch` of these pings when already computed.
    Returns:
        :class:`JointFix` with ``P`` pings (``ambiguous`` from step 3).
    """

    observed_s, observed_mask = _prepare(observed_s, observed_mask)
    if single is None:
        single = joint_localise_batch(param, box, st, js, observed_s, observed_mask, batch_size=min(batch_size, observed_s.shape[0]),
                                      grid_pred=grid_pred)
    p_nom = param.nominal()
    var = jnp.diagonal(single.environment_covariance, axis1=-2, axis2=-1)  # [P, K]
    w = jnp.where(single.converged[:, 0:1] & jnp.all(jnp.isfinite(var) & (var > 0), axis=-1, keepdims=True), 1.0 / jnp.where(var > 0, var, 1.0), 0.0)
    p_mean = jnp.where(jnp.sum(w, axis=0) > 0, jnp.sum(w * jnp.nan_to_num(single.environment), axis=0) / jnp.maximum(jnp.sum(w, axis=0), 1e-300), p_nom)
    pos0 = jnp.stack([single.range_m[:, 0], single.depth_m[:, 0], single.emission_s[:, 0]], axis=1)
    first = _jit_refine_pings(param, box, st, js, observed_s, observed_mask, pos0, p_mean)
    # step 3: re-localise each ping in the estimated environment, then polish
    model = param.apply(first.environment)
    fix = localise_batch(model, box, st, observed_s, observed_mask, batch_size=min(batch_size, observed_s.shape[0]))
    use = fix.valid[:, 0]
    pos1 = jnp.where(use[:, None], jnp.stack([fix.range_m[:, 0], fix.depth_m[:, 0], fix.emission_s[:, 0]], axis=1),
                     jnp.stack([first.range_m, first.depth_m, first.emission_s], axis=1))
    final = _jit_refine_pings(param, box, st, js, observed_s, observed_mask, pos1, first.environment)
    second = fix.valid[:, 1]
    na = lambda a: jnp.where(second, a, jnp.nan)  # noqa: E731
    return dataclasses.replace(final, ambiguous=fix.ambiguous & use, alt_range_m=na(fix.range_m[:, 1]), alt_depth_m=na(fix.depth_m[:, 1]),
                               alt_cost=na(fix.cost[:, 1]), alt_environment=final.environment)


_jit_refine_pings = jax.jit(joint_refine_pings)


__all__ = [
    "IMAGE_PARAMETERS", "ImageParametrisation", "JointFix", "JointSettings", "ProfileParametrisation", "delays_and_joint_jacobian",
    "image_parametrisation", "joint_localise_batch", "joint_localise_one", "joint_localise_one_jit", "joint_localise_pings",
    "joint_refine_pings", "linear_profile_basis",
]
