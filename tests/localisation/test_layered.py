"""The closed-form eigenray model of C-linear water over a flat bottom (acoustix.localisation.layered)
against independent truth: the image method (isovelocity), the closed-form travel time of a linear
gradient (direct path, its gradient and Hessian), and Bellhop's arrivals for the shared
shallow-downward case."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import make_environment, ssp
from acoustix.localisation.layered import LayeredDelayModel, layered_applies, layered_delay_model, layered_eigenrays, layered_profile


def _env(depths, speeds, bottom_m):
    return make_environment(ssp.tabulated(np.asarray(depths, float), np.asarray(speeds, float), "c-linear"), bottom_m)


@jax.jit
def _eigenrays(model, r, z):
    return jax.vmap(lambda a, b: layered_eigenrays(model, a, b))(r, z)


def _linear_tau(r, zs, z, c0, g):
    """Travel time of the direct path in c = c0 + g z: arccosh(1 + g^2 d^2 / (2 c(zs) c(z))) / |g|."""
    c1, c2 = c0 + g * zs, c0 + g * z
    return np.arccosh(1.0 + g * g * (r * r + (z - zs) ** 2) / (2.0 * c1 * c2)) / abs(g)


def test_isovelocity_layer_is_the_image_method():
    """g = 0 in every layer (three layers of 1500 m/s): every path with at most two reflections, each
    delay and slowness as the image method's straight lines."""
    from acoustix.rays.image import image_arrivals

    zs, depth = 30.0, 100.0
    model = layered_delay_model(_env([0.0, 40.0, 71.0, 100.0], [1500.0] * 4, depth), zs, span_rad=math.radians(89.0), max_bounces=2)
    pts = np.array([[37.0, 61.0], [480.0, 12.5], [1500.0, 90.0], [12.0, 30.5], [250.0, 29.0]])
    e = jax.device_get(_eigenrays(model, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1])))
    for i, (r, z) in enumerate(pts):
        img = image_arrivals(zs, r, z, depth, 1500.0, max_bounces=2)
        want = np.sort(np.asarray(img.delay_s))
        got = np.sort(e["delay_s"][i][e["valid"][i]])
        assert got.shape == want.shape == (5,)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
        # the slowness of each path: (r, z - z_image) / (c L), the unit vector from its image over c
        ok = e["valid"][i]
        slow = np.hypot(e["xi"][i][ok], e["zeta"][i][ok])
        np.testing.assert_allclose(slow, 1.0 / 1500.0, rtol=1e-12)


def test_linear_gradient_direct_path_and_its_field():
    """c = 1520 - 0.3 z (the shallow-downward profile) split into three layers at arbitrary depths:
    the direct path (one going down, one launched up that turns above the source) has the closed-form
    travel time; its slowness and second derivatives are those of the closed form (finite
    differences)."""
    c0, g, zs = 1520.0, -0.3, 20.0
    nodes = np.array([0.0, 17.3, 58.1, 100.0])
    env = _env(nodes, c0 + g * nodes, 100.0)
    assert layered_applies(env)
    zn, cn = layered_profile(env)
    np.testing.assert_allclose(zn, nodes)
    model = layered_delay_model(env, zs, span_rad=math.radians(89.0), max_bounces=2)
    assert isinstance(model, LayeredDelayModel)
    pts = np.array([[1000.0, 40.0], [37.0, 61.0], [1733.1, 12.4], [290.0, 8.0], [1210.9, 93.0]])
    e = jax.device_get(_eigenrays(model, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1])))
    tau = lambda r, z: _linear_tau(r, zs, z, c0, g)  # noqa: E731
    zc = -c0 / g  # the rays are arcs of circles centred at the depth where c would be 0
    for i, (r, z) in enumerate(pts):
        direct = e["valid"][i] & (e["n_surface"][i] == 0) & (e["n_bottom"][i] == 0)
        # the direct path's arc: centre (xc, zc) equidistant from the source and the receiver; its
        # shallowest point is zc - radius where the centre lies between them: above the surface, the
        # direct path does not exist (1733.1 m, 12.4 m)
        xc = (r * r + (zc - z) ** 2 - (zc - zs) ** 2) / (2.0 * r)
        top = zc - math.hypot(xc, zc - zs) if 0.0 < xc < r else min(zs, z)
        if top < 0.0:
            assert direct.sum() == 0
            continue
        assert direct.sum() == 1
        k = int(np.nonzero(direct)[0][0])
        assert abs(e["delay_s"][i][k] - tau(r, z)) < 1e-12
        h = 1e-3
        # (the central differences' own error is ~1e-11 s/m here)
        assert abs(e["xi"][i][k] - (tau(r + h, z) - tau(r - h, z)) / (2 * h)) < 1e-10
        assert abs(e["zeta"][i][k] - (tau(r, z + h) - tau(r, z - h)) / (2 * h)) < 1e-10
        h = 0.5
        t_rr = (tau(r + h, z) - 2 * tau(r, z) + tau(r - h, z)) / h**2
        t_zz = (tau(r, z + h) - 2 * tau(r, z) + tau(r, z - h)) / h**2
        t_rz = (tau(r + h, z + h) - tau(r - h, z + h) - tau(r + h, z - h) + tau(r - h, z - h)) / (4 * h * h)
        for name, want in (("t_rr", t_rr), ("t_rz", t_rz), ("t_zz", t_zz)):
            assert abs(e[name][i][k] - want) < 1e-4 * np.max(np.abs([t_rr, t_rz, t_zz])) + 1e-12, name
    # the point (1000 m, 40 m): the direct path is launched upward (-4.52 deg) and turns above the source
    k = int(np.nonzero(e["valid"][0] & (e["n_surface"][0] == 0) & (e["n_bottom"][0] == 0))[0][0])
    assert -4.6 < math.degrees(e["launch_rad"][0][k]) < -4.4


def test_shallow_downward_matches_bellhop():
    """Every receiver of Bellhop's shallow-downward run (sdown_A_2001_step1.env): each of our paths
    (at most two reflections) has a Bellhop arrival of its signature within 0.6 us (no surface
    reflection) or 3 us (surface-reflected, launched more than 1 degree from the surface-grazing
    angle: Bellhop's beams near grazing are off by tens of us, see the test body)."""
    from acoustix.io.bellhop import read_env
    from tests.conftest import load_reference, reference_dir

    rx = load_reference("shallow_downward_step1m.json.gz")["receivers"]
    case = read_env(reference_dir() / "bellhop" / "sdown_A_2001_step1.env")
    model = layered_delay_model(case.environment, float(case.source_depths_m[0]), span_rad=math.radians(89.0), max_bounces=2)
    e = jax.device_get(_eigenrays(model, jnp.asarray([r["range_m"] for r in rx]), jnp.asarray([r["depth_m"] for r in rx])))
    grazing = math.degrees(math.acos((1520.0 - 0.3 * 20.0) / 1520.0))
    n_checked = 0
    for i, r in enumerate(rx):
        for j in np.nonzero(e["valid"][i])[0]:
            sig = (int(e["n_surface"][i][j]), int(e["n_bottom"][i][j]))
            if sig[0] > 0 and abs(abs(math.degrees(e["launch_rad"][i][j])) - grazing) <= 1.0:
                continue
            theirs = [a["delay_s"] for a in r["arrivals"] if (a["n_top_bounces"], a["n_bot_bounces"]) == sig]
            if not theirs:
                continue
            miss = min(abs(t - e["delay_s"][i][j]) for t in theirs)
            assert miss < (0.6e-6 if sig[0] == 0 else 3e-6), (r["range_m"], r["depth_m"], sig, miss)
            n_checked += 1
    assert n_checked > 1000


def test_rejects_what_it_does_not_describe():
    env = make_environment(ssp.tabulated(np.array([0.0, 50.0, 100.0]), np.array([1500.0, 1490.0, 1510.0]), "pchip"), 100.0)
    assert not layered_applies(env)
    with pytest.raises(ValueError, match="c-linear"):
        layered_profile(env)
    with pytest.raises(ValueError, match="source depth"):
        layered_delay_model(_env([0.0, 100.0], [1500.0, 1490.0], 100.0), 120.0, span_rad=1.0)


@pytest.mark.slow
def test_multilayer_duct_matches_the_ray_tracer():
    """Three C-linear layers with a sound-speed maximum at 30 m (a surface duct around the source at
    25 m) and a deep minimum: every eigenray of the ray tracer (exact arcs, Newton-refined; at most two
    reflections) is one of the closed-form model's, and the delays agree to 1e-11 s."""
    from acoustix.rays.arrivals import receiver_arrivals
    from acoustix.rays.trace import steps_for

    env = _env([0.0, 30.0, 70.0, 100.0], [1500.0, 1505.0, 1490.0, 1496.0], 100.0)
    zs = 25.0
    model = layered_delay_model(env, zs, span_rad=math.radians(80.0), max_bounces=2)
    r = np.array([1799.6, 1562.6, 1753.4, 420.0, 95.0])
    z = np.array([45.1, 50.4, 76.3, 10.0, 88.0])
    e = jax.device_get(_eigenrays(model, jnp.asarray(r), jnp.asarray(z)))
    fan = np.radians(np.linspace(-80.0, 80.0, 2001))
    eig, _ = receiver_arrivals(env, zs, r, z, launch_angles_rad=fan, ds_m=1.0, n_steps=steps_for(env, zs, float(r.max()), 1.0, fan[-1]),
                               n_max=64, refine=True)
    eig = jax.device_get(eig)
    n = 0
    for i in range(len(r)):
        ours = {(int(a), int(b)): [] for a, b in zip(e["n_surface"][i], e["n_bottom"][i])}
        for j in np.nonzero(e["valid"][i])[0]:
            ours[(int(e["n_surface"][i][j]), int(e["n_bottom"][i][j]))].append(e["delay_s"][i][j])
        for j in np.nonzero(eig.valid[i] & (eig.n_surface[i] + eig.n_bottom[i] <= 2))[0]:
            mine = ours.get((int(eig.n_surface[i][j]), int(eig.n_bottom[i][j])), [])
            assert mine and min(abs(d - eig.delay_s[i][j]) for d in mine) < 1e-11, (r[i], z[i], eig.n_surface[i][j], eig.n_bottom[i][j])
            n += 1
    assert n >= 15
