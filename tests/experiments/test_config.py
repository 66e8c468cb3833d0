"""Config loading: defaults, round trip, and one clear error per kind of bad input."""

import math
import re
from pathlib import Path

import pytest

from acoustix.errors import ConfigError
from acoustix.experiments.config import Config, config_from_mapping, config_reference_markdown, default_config, load_config
from tests.conftest import ROOT


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "case.toml"
    p.write_text(text)
    return p


def test_default_is_the_thesis_scenario():
    cfg = default_config()
    assert cfg.environment.water_depth_m == 100.0
    assert cfg.environment.sound_speed_m_s == 1500.0
    assert (cfg.source.range_m, cfg.source.depth_m) == (0.0, 65.0)
    ranges, depths = cfg.receivers.positions()
    assert len(ranges) == 3116 == 76 * 41
    assert (ranges.min(), ranges.max(), depths.min(), depths.max()) == (50.0, 200.0, 10.0, 90.0)
    # depth-major like Bellhop: the first 76 receivers share the first depth
    assert set(depths[:76]) == {10.0} and ranges[1] - ranges[0] == 2.0


def test_round_trip_through_resolved_toml(tmp_path):
    src = write(tmp_path, """
name = "rt"
[source]
depth_m = 40.0
[receivers]
positions_m = [[100.0, 20.0], [150.0, 30.5]]
[sweep]
environment.sound_speed_m_s = [1480.0, 1500.0]
"source.depth_m" = [30.0, 40.0]
""")
    cfg = load_config(src)
    again = load_config(write(tmp_path, cfg.to_toml()))
    assert again == cfg
    assert cfg.sweep.params == (("environment.sound_speed_m_s", (1480.0, 1500.0)), ("source.depth_m", (30.0, 40.0)))
    assert len(cfg.sweep.points()) == 4
    assert cfg.at(cfg.sweep.points()[1]).source.depth_m == 40.0


def test_every_shipped_config_validates():
    files = sorted((ROOT / "configs").glob("*.toml"))
    assert files
    for f in files:
        load_config(f)


@pytest.mark.parametrize(
    "text, key, expected",
    [
        ("[source]\ndepht_m = 3.0\n", "source.depht_m", "did you mean 'depth_m'"),
        ("colour = 1\n", "colour", "unknown key"),
        ("[environment]\nwater_depth_m = \"deep\"\n", "environment.water_depth_m", "expected a number, got string"),
        ("[run]\nchunk_size = 2.5\n", "run.chunk_size", "expected an integer"),
        ("[output]\nfigures = 1\n", "output.figures", "expected true or false"),
        ("[source]\ndepth_m = -5.0\n", "source.depth_m", "expected a value > 0"),
        ("[environment]\nsound_speed_m_s = nan\n", "environment.sound_speed_m_s", "expected a finite number"),
        ("[source]\ndepth_m = 120.0\n", "source.depth_m", "above the bottom"),
        ("[receivers]\ndepths_m = [10.0, 130.0]\n", "receivers.depths_m[1]", "receiver below the bottom"),
        ("[receivers]\nranges_m = {start = 50.0, stop = 200.0}\n", "receivers.ranges_m.step", "missing required value"),
        ("[receivers]\nranges_m = {start = 50.0, stop = 20.0, step = 2.0}\n", "receivers.ranges_m", "stop >= start"),
        ("[receivers]\npositions_m = [[100.0, 20.0, 3.0]]\n", "receivers.positions_m[0]", "array of 2 values"),
        ("[receivers]\npositions_m = [[100.0, 20.0]]\ndepths_m = [3.0]\n", "receivers.positions_m", "not both"),
        ("[receivers]\npositions_m = [[100.0, 101.0]]\n", "receivers.positions_m[0]", "below the bottom"),
        ("[surface]\nkind = 'vacuum'\n", "surface", "unknown key"),
        ("[environment.surface]\nkind = 'soft'\n", "environment.surface.kind", "expected one of 'vacuum', 'rigid'"),
        ("job = 'nope'\n", "job", "expected one of"),
        ("[rays]\norder = 3\n", "rays.order", "expected one of 2, 4, got integer 3"),  # no silent 4th order
        ("[sweep]\nray_amont = [1, 2]\n", "sweep.ray_amont", "unknown sweep parameter"),
        ("[sweep]\nsound_speed_m_s = [1500.0]\n", "sweep.sound_speed_m_s", "ambiguous parameter; write one of: environment.sound_speed_m_s, environment.bottom.sound_speed_m_s"),
        ("[sweep]\n\"source.depth_m\" = 30.0\n", "sweep.source.depth_m", "non-empty list"),
        ("[sweep]\n\"source.depth_m\" = [30.0, -1.0]\n", "sweep.source.depth_m[1]", "> 0"),
        ("[sweep]\n\"source.depth_m\" = [30.0, 150.0]\n", "source.depth_m", "sweep point source.depth_m=150.0"),
        ("[sweep]\nchunk_size = [1, 2]\n", "sweep.chunk_size", "unknown sweep parameter"),
    ],
)
def test_bad_values_name_file_key_and_expectation(tmp_path, text, key, expected):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {key}: "), msg
    assert expected in msg, msg


def test_broken_toml_and_missing_file(tmp_path):
    path = write(tmp_path, "[source\ndepth_m = 3\n")
    with pytest.raises(ConfigError, match=re.escape(f"{path}: invalid TOML")):
        load_config(path)
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "absent.toml")
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00junk")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(binary)


BAD_CONFIGS = [
    ("[source]\ndepht_m = 3.0\n", "source.depht_m"),
    ("[environment]\nwater_depth_m = 'x'\n", "environment.water_depth_m"),
    ("[source]\ndepth_m = -1.0\n", "source.depth_m"),
    ("[receivers]\ndepths_m = [200.0]\n", "receivers.depths_m[0]"),
    ("[source\n", "invalid TOML"),
]


@pytest.mark.parametrize("text, key", BAD_CONFIGS)
def test_cli_validate_exits_nonzero_without_traceback(tmp_path, cli, cli_here, text, key):
    path = write(tmp_path, text)
    # the first case as a user runs it (a fresh process: nothing else on its stderr), the others in
    # this process (the same exit code and message, without a JAX start each)
    run = cli if (text, key) == BAD_CONFIGS[0] else cli_here
    for command in ("validate", "run"):
        res = run(command, str(path), cwd=tmp_path)
        assert res.returncode == 2, res
        assert "Traceback" not in res.stderr
        assert key in res.stderr and str(path) in res.stderr, res.stderr
        assert res.stderr.count("\n") == 1


def test_cli_validate_prints_resolved_config(tmp_path, cli):
    path = write(tmp_path, "[source]\ndepth_m = 40.0\n[sweep]\nenvironment.sound_speed_m_s = [1490.0, 1510.0]\n")
    res = cli("validate", str(path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "depth_m = 40.0" in res.stdout
    assert "water_depth_m = 100.0" in res.stdout  # defaults filled in
    assert "2 sweep point(s) x 3116 item(s)" in res.stdout
    # what it prints is itself a valid config of the same experiment
    body = res.stdout.split("\n# OK")[0]
    assert config_from_mapping(__import__("tomllib").loads(body)) == load_config(path)


def test_readme_config_reference_is_current():
    readme = (ROOT / "README.md").read_text()
    block = readme.split("<!-- config-reference:start -->\n", 1)[1].split("\n<!-- config-reference:end -->", 1)[0]
    assert block == config_reference_markdown(), "run: python experiments/update_readme_reference.py"
    for line in block.splitlines()[2:]:
        assert line.split("|")[1].strip().strip("`") in readme


TABLE = '[environment.ssp]\nkind = "table"\ndepths_m = [0.0, 100.0]\nspeeds_m_s = [1500.0, 1520.0]\n'
SLOPE = '[environment.bathymetry]\nranges_m = [0.0, 300.0]\ndepths_m = [100.0, 95.0]\n'


def test_arrivals_method_auto_resolves_and_explicit_image_is_refused(tmp_path):
    from acoustix.experiments.build import arrivals_method

    assert default_config().arrivals.method == "auto"
    assert arrivals_method(load_config(ROOT / "configs" / "thesis_default.toml")) == "image"
    assert arrivals_method(load_config(write(tmp_path, TABLE))) == "rays"
    assert arrivals_method(load_config(write(tmp_path, SLOPE))) == "rays"
    for env in (TABLE, SLOPE, '[arrivals]\nmethod = "rays"\n[sweep]\n"environment.ssp.kind" = ["isovelocity", "munk"]\n'):
        with pytest.raises(ConfigError, match="image method is exact only") as err:
            load_config(write(tmp_path, env + '[arrivals]\nmethod = "image"\n' if "[arrivals]" not in env
                              else env.replace('method = "rays"', 'method = "image"')))
        assert err.value.key == "arrivals.method"
