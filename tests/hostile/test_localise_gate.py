"""Item 1: the exhaustive localiser never reports converged without passing the residual gate."""

from __future__ import annotations

import json


def test_exhaustive_unexplained_delays_not_converged(tmp_path, acx):
    cfg = tmp_path / "scene.toml"
    cfg.write_text('[source]\ndepth_m = 65.0\n[localise]\nexhaustive_ray_amount = 100\nexhaustive_ds_m = 2.0\n')
    d = tmp_path / "d.json"
    d.write_text(json.dumps({"delays_s": [0.001, 0.0015, 0.002, 5.0]}))
    res = acx("localise", cfg, "--delays", d, "--method", "exhaustive", "--unsynchronised")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["converged"] is False
    assert data["solutions"] == []
    assert "does not explain" in data["message"] or "no complete set" in data["message"]
