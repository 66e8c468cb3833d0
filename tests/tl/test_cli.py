"""`acoustix tl` and `acoustix bellhop` (run type C) on a small .env: the .shd they write holds the field
the Python API computes, and it is Bellhop-like (TL close to the image-method sum of the first paths)."""

from __future__ import annotations

import numpy as np

from acoustix.cli.main import main as cli
from acoustix.io.shd import read_shd

ENV = """'tl_cli'
1500.0
1
'CVW'
0 0.0 100.0
  0.0 1500.0 /
100.0 1500.0 /
'V' 0.0
1
30.0 /
5
10.0 90.0 /
6
0.25 0.5 /
'CG'
801
-45.0 45.0 /
0.0 110.0 0.6
"""


def _image_field(zs, depths, ranges, k, n_images=6):
    """Coherent field of an isovelocity waveguide between two pressure-release boundaries (image sum,
    images up to ``n_images`` reflections; the fan of +-45 deg keeps only rays that steep or flatter)."""
    d, r = np.meshgrid(depths, ranges, indexing="ij")
    h = 100.0
    p = np.zeros(d.shape, complex)
    for m in range(-n_images, n_images + 1):
        for z_img, sign in ((2 * m * h + zs, 1.0), (2 * m * h - zs, -1.0)):
            dz = d - z_img
            rr = np.hypot(r, dz)
            n_refl = abs(2 * m) if sign > 0 else abs(2 * m - 1)
            ok = np.abs(dz) / rr <= np.sin(np.radians(45.0)) + 1e-9
            p += np.where(ok, sign * (-1.0) ** (n_refl - (0 if sign > 0 else 1)) * np.exp(-1j * k * rr) / rr, 0)
    return -p


def test_tl_and_bellhop_write_the_same_field(tmp_path, capsys):
    env = tmp_path / "case.env"
    env.write_text(ENV)
    assert cli(["tl", str(env), "--shd", str(tmp_path / "a.shd"), "--plot", str(tmp_path / "a.png"), "--npz", str(tmp_path / "a.npz")]) == 0
    assert (tmp_path / "a.png").stat().st_size > 1000
    a = read_shd(tmp_path / "a.shd")
    assert cli(["bellhop", str(tmp_path / "case")]) == 0
    b = read_shd(tmp_path / "case.shd")
    np.testing.assert_allclose(b.pressure, a.pressure, rtol=1e-6, atol=1e-9)
    npz = np.load(tmp_path / "a.npz")
    np.testing.assert_allclose(npz["tl_db"], a.tl_db, atol=1e-4)
    assert "coherent field" in (tmp_path / "case.prt").read_text()
    # against the image sum (vacuum bottom: |R| = 1, so every image within the fan counts)
    exact = _image_field(30.0, a.receiver_depths_m, a.receiver_ranges_m, 2 * np.pi * 1500.0 / 1500.0)
    err = np.abs(a.tl_db[0] - (-20 * np.log10(np.abs(exact))))
    lit = np.abs(exact) > 0.3 * np.median(np.abs(exact))
    assert np.median(err[lit]) < 0.5, np.median(err[lit])
