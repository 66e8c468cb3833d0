"""Ray chunks and matched-filter batches split over two host devices give the single-device results (run in a subprocess, since
the device count is fixed when JAX starts)."""

import json
import os
import re
import subprocess
import sys
import textwrap

import jax
import pytest

from acoustix.parallel import map_over_devices, request_host_devices

SCRIPT = textwrap.dedent(
    """
    import json, sys
    from acoustix.parallel import request_host_devices
    assert request_host_devices(2) == 2
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    from acoustix.environment import make_environment, ssp as ssp_mod
    from acoustix.environment.boundaries import boundary
    from acoustix.rays.arrivals import grid_arrivals
    from acoustix.rays.trace import steps_for

    assert jax.local_device_count() == 2
    env = make_environment(ssp_mod.tabulated([0.0, 30.0, 100.0], [1500.0, 1490.0, 1495.0], "c-linear"), 100.0,
                           bottom=boundary("fluid", 1600.0, 1.8, 0.2))
    ranges, depths = np.arange(50.0, 201.0, 10.0), np.arange(10.0, 91.0, 10.0)
    fan = jnp.radians(jnp.linspace(-80.0, 80.0, 301))
    ns = steps_for(env, 40.0, 200.0, 50.0, np.radians(80.0))
    out = {}
    for dev in (1, 2):
        e, n = grid_arrivals(env, 40.0, ranges, depths, launch_angles_rad=fan, ds_m=50.0, n_steps=ns, n_max=24,
                             min_boundary_amplitude=0.005, ray_chunk=64, devices=dev)
        out[dev] = {k: np.asarray(getattr(e, k)) for k in ("delay_s", "amplitude", "phase_rad", "launch_angle_rad", "n_surface",
                                                           "n_bottom", "valid")}
        out[dev]["n_found"] = np.asarray(n)
    same = {k: bool(np.array_equal(out[1][k], out[2][k])) for k in out[1]}
    # the matched filter split over the devices (an odd batch: shares padded) against one device
    from acoustix.signals import correlation
    rng = np.random.default_rng(1)
    y, x = jnp.asarray(rng.standard_normal((7, 300))), jnp.asarray(rng.standard_normal(50))
    for name in ("correlate", "envelope"):
        fn = getattr(correlation, name)
        one, two = np.asarray(fn(y, x)), np.asarray(fn(y, x, devices=2))
        same[name] = bool(one.shape == two.shape and np.max(np.abs(one - two)) <= 1e-12 * np.max(np.abs(one)))
    print(json.dumps({"same": same, "n_valid": int(out[1]["valid"].sum())}))
    """
)


@pytest.mark.slow
def test_two_host_devices_equal_one(tmp_path):
    # the suite's other XLA flags stay (the same compile options as the rest of the run), less a device
    # count set from outside (it would override the script's request) and the suite's backend level
    # (ACOUSTIX_TEST_XLA_OPT, with the LLVM passes it turns off): bit-equality across device counts is a
    # claim about XLA's default level, at -O0 the one- and two-device programs round differently
    flags = re.sub(r"--xla_(force_host_platform_device_count=\d+|backend_optimization_level=\d+|llvm_disable_expensive_passes=\w+)",
                   "", os.environ.get("XLA_FLAGS", ""))
    env = dict(os.environ, XLA_FLAGS=" ".join(flags.split()))
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["n_valid"] > 500
    assert all(res["same"].values()), res["same"]


def test_map_over_devices_is_lax_map_on_one_device():
    import jax.numpy as jnp

    xs = jnp.arange(12.0).reshape(4, 3)
    got = map_over_devices(lambda x: (x * 2.0).sum(), xs, n_devices=1)
    assert jnp.array_equal(got, jax.lax.map(lambda x: (x * 2.0).sum(), xs))


def test_request_host_devices_too_late_or_overridden(monkeypatch):
    # this process has started JAX already: the request changes nothing
    jax.numpy.zeros(1).block_until_ready()
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert request_host_devices(2) is None
    # an explicit user setting wins
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=3")
    assert request_host_devices(2) is None
