"""Shape buckets: padded sizes are few, the padding changes no result, and a case of similar size
compiles nothing new."""

import jax
import numpy as np
import pytest

from acoustix.experiments.buckets import bucket, bucket_steps, pad_fan, pad_ranges


def test_buckets_are_few_and_cover():
    sizes = [bucket(n) for n in range(1, 1025)]
    assert all(s >= n for n, s in zip(range(1, 1025), sizes))
    assert sorted(set(sizes)) == [8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024]
    assert all(bucket_steps(n) >= n and bucket_steps(n) <= max(16, 1.19 * n + 1) for n in range(1, 5000))
    assert {bucket_steps(n) for n in range(109, 217)} == {128, 153, 182, 216}  # four per octave


def test_padding_keeps_the_input():
    fan = np.linspace(-1.0, 1.0, 2001)
    padded = pad_fan(fan)
    assert padded.shape == (2048,) and np.array_equal(padded[:2001], fan) and np.all(padded[2001:] == fan[-1])
    assert pad_fan(fan[:101]).shape == (128,)
    r = pad_ranges([150.0, 100.0, 200.0, 150.0])
    assert r.shape == (8,) and np.all(np.diff(r) > 0) and np.all(r > 0) and set([100.0, 150.0, 200.0]) <= set(r)
    assert np.array_equal(pad_ranges(np.arange(1.0, 9.0)), np.arange(1.0, 9.0))


@pytest.fixture
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def _case(ranges_m, depths_m, n_rays):
    from acoustix.environment import isovelocity_waveguide
    from acoustix.experiments.build import TracerSettings
    from acoustix.rays.trace import steps_for

    env = isovelocity_waveguide(100.0)
    fan = np.radians(np.linspace(-60.0, 60.0, n_rays))
    n_steps = steps_for(env, 65.0, float(np.max(ranges_m)), 5.0, float(np.max(np.abs(fan))))
    return dict(env=env, source_depth_m=65.0, ranges_m=np.asarray(ranges_m, float), depths_m=np.asarray(depths_m, float),
                tracer=TracerSettings(fan, 5.0, n_steps, n_max=8, order=4, min_boundary_amplitude=0.0))


def test_similar_case_reuses_the_compiled_tracer_and_padding_changes_nothing(x64):
    """3 receivers then 8 (4 ranges x 2 depths), 101 rays then 121: the `acoustix arrivals` path
    compiles the tracer's programs once. The padded fan and sample ranges add no eigenray and lose
    none: each receiver's eigenrays are the exact image-method paths inside the fan."""
    from acoustix.cli.arrivals import compute
    from acoustix.rays import arrivals as ra
    from acoustix.rays.image import image_arrivals

    before = ra._fan_columns._cache_size(), ra._column_entries._cache_size()
    compute(_case([100.0, 150.0, 200.0], [30.0], 101))
    after_first = ra._fan_columns._cache_size(), ra._column_entries._cache_size()
    case = _case([90.0, 140.0, 170.0, 195.0], [20.0, 45.0], 121)
    eig, n_found = compute(case)
    after_second = ra._fan_columns._cache_size(), ra._column_entries._cache_size()
    assert after_first[0] - before[0] <= 1 and after_first[1] - before[1] <= 1
    assert after_second == after_first, "the second case compiled the tracer again"

    valid, delay = np.asarray(eig.valid), np.asarray(eig.delay_s)
    k = 0
    for z in case["depths_m"]:  # depth-major, like Bellhop
        for r in case["ranges_m"]:
            img = image_arrivals(65.0, r, z, 100.0, 1500.0, max_bounces=12)
            d, th = np.asarray(img.delay_s), np.abs(np.asarray(img.launch_angle_rad))
            inside = np.argsort(np.where(th < np.radians(60.0), d, np.inf))[:8]
            inside = inside[th[inside] < np.radians(60.0)]
            found = np.sort(delay[k][valid[k]])
            assert len(found) >= 3 and len(np.unique(np.round(found, 10))) == len(found), (r, z, found)
            # every eigenray is an image path inside the fan (none from the padding) ...
            assert np.all(np.min(np.abs(found[:, None] - d[None, th < np.radians(60.0)]), axis=1) < 1e-7), (r, z)
            # ... and every path well inside the fan among the earliest eight is found
            core = d[inside][th[inside] < np.radians(59.0)]
            assert np.all(np.min(np.abs(core[:, None] - found[None, :]), axis=1) < 1e-7), (r, z)
            k += 1


def test_a_new_delay_count_reuses_the_compiled_localiser(tmp_path):
    """4 and then 5 observed delays (image-method model, exact delays) are one compiled localiser:
    the count is padded to a bucket with masked entries, and both fixes are exact."""
    from acoustix.experiments.config import default_config
    from acoustix.experiments.fix import localise_delays, stored_program
    from acoustix.localisation import gradient as gr

    def image(r, z, zs=65.0, depth=100.0, c=1500.0):  # direct, S, B, SB, BS paths (vacuum surface, flat bottom)
        return sorted(float(np.hypot(r, z - zi) / c) for zi in (zs, -zs, 2 * depth - zs, zs - 2 * depth, zs + 2 * depth))

    cfg = default_config().at({"source.depth_m": 65.0})
    program = stored_program(gr.localise_one_jit)
    before = program._cache_size()
    for n, (r, z) in ((4, (140.0, 25.0)), (5, (90.0, 70.0))):
        res = localise_delays(cfg, image(r, z)[:n], method="gradient", unsynchronised=False, sigma_s=None, where="delays")
        best = res["solutions"][0]
        assert res["converged"] and abs(best["range_m"] - r) < 1e-3 and abs(best["depth_m"] - z) < 1e-3
        assert res["n_delays"] == n
    assert program._cache_size() - before <= 1
