"""Item 3: impossible physics in .env files and configs is refused with one clear line."""

from __future__ import annotations

import pytest

from acoustix.errors import AcoustixError

BASE = """'hostile'
{freq}
1
'{sspopt}'
0  0.0  100.0
    0.0  {c0} /
  100.0  1500.0 /
'{bopt}' 0.0
 100.0  1600.0  0.0  1.8  0.2  0.0 /
1
{sd} /
{nrd}
{rd} /
{nr}
{rr} /
'{run}'
{nbeams}
-89.0 89.0 /
1.0  110.0  0.21
"""
GOOD = dict(freq="25000.0", sspopt="CVW", c0="1500.0", bopt="A", sd="65.0", nrd="3", rd="10.0 90.0", nr="4",
            rr="0.05 0.2", run="A", nbeams="51")


def write_env(tmp_path, name="case", bty=None, **over):
    p = tmp_path / f"{name}.env"
    p.write_text(BASE.format(**(GOOD | over)))
    if bty is not None:
        (tmp_path / f"{name}.bty").write_text(bty)
    return p


def test_good_case_reads(tmp_path):
    from acoustix.io.bellhop import read_env

    case = read_env(write_env(tmp_path))
    assert case.n_beams == 51 and case.receiver_ranges_m.size == 4


@pytest.mark.parametrize("over, needle", [
    (dict(sd="150.0"), "above the bottom"),
    (dict(sd="-5.0"), "below the surface"),
    (dict(c0="0.0"), "sound speed"),
    (dict(c0="-1500.0"), "sound speed"),
    (dict(c0="nan"), "sound speed"),
    (dict(freq="nan"), "requency"),
    (dict(run="A    3"), "3-D"),
    (dict(rd="10.0 120.0"), "below the bottom"),
    (dict(rr="-0.2 0.2"), "ranges >= 0"),
    (dict(nbeams="-5"), "NBEAMS"),
    (dict(nbeams="2.5"), "NBEAMS"),
    (dict(nr="0"), "number of receiver ranges"),
    (dict(nr="100000000", nrd="100000000"), "number of receiver"),
    (dict(nr="5000", nrd="5000"), "receivers"),
])
def test_impossible_env_refused(tmp_path, over, needle):
    from acoustix.io.bellhop import read_env

    with pytest.raises(AcoustixError, match=None) as exc:
        read_env(write_env(tmp_path, **over))
    assert needle in str(exc.value), str(exc.value)
    assert str(tmp_path) in str(exc.value)


def test_receivers_under_bty(tmp_path):
    from acoustix.io.bellhop import read_env

    p = write_env(tmp_path, bopt="A*", rd="10.0 60.0", bty="'L'\n2\n0.0 100.0\n0.2 40.0\n")
    with pytest.raises(AcoustixError, match="below the bottom"):
        read_env(p)


@pytest.mark.parametrize("bty, needle", [("", "ended early"), ("'L'\n0\n", "bathymetry points"), ("'L'\n2\n0.0 -5\n1 -5\n", "depths")])
def test_bad_bty(tmp_path, bty, needle):
    from acoustix.io.bellhop import read_env

    with pytest.raises(AcoustixError, match=needle):
        read_env(write_env(tmp_path, bopt="A*", bty=bty))


def test_not_a_file(tmp_path):
    from acoustix.io.bellhop import read_env

    (tmp_path / "x.env").mkdir()
    with pytest.raises(AcoustixError, match="is a directory"):
        read_env(tmp_path / "x.env")
    (tmp_path / "bin.env").write_bytes(b"'t'\n\xff\xfe\x00 25000\n")
    with pytest.raises(AcoustixError, match="not UTF-8"):
        read_env(tmp_path / "bin.env")


@pytest.mark.parametrize("text, key", [
    ('name = "../../escape"\n', "name"),
    ('name = "/tmp/abs-name"\n', "name"),
    ('[environment.ssp]\nkind = "table"\ndepths_m = [0.0, 100.0]\nspeeds_m_s = [0.0, 1500.0]\n', "environment.ssp"),
    ('[environment.ssp]\nkind = "table"\ndepths_m = [0.0, 100.0]\nspeeds_m_s = [-1500.0, -1500.0]\n', "environment.ssp"),
    ('[environment]\nsound_speed_m_s = 0.5\n', "environment.sound_speed_m_s"),
    ('[environment.bathymetry]\nranges_m = [0.0, 200.0]\ndepths_m = [100.0, 20.0]\n', "receivers"),
    ('[environment.bathymetry]\nranges_m = [0.0, 200.0]\ndepths_m = [60.0, 100.0]\n', "source.depth_m"),
])
def test_impossible_config_refused(tmp_path, text, key):
    from acoustix.errors import ConfigError
    from acoustix.experiments.config import load_config

    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    assert exc.value.key == key, str(exc.value)


def test_ssp_extrapolating_to_negative_speed_is_named(tmp_path):
    from acoustix.errors import ConfigError
    from acoustix.experiments.build import environment as environment_from_config
    from acoustix.experiments.config import load_config

    p = tmp_path / "c.toml"
    # nodes stop at 50 m with -40 (m/s)/m; the 100 m column extrapolates to 1500 - 40*100 < 0
    p.write_text('[source]\ndepth_m = 20.0\n[receivers]\nranges_m = [100.0]\ndepths_m = [30.0]\n'
                 '[environment.ssp]\nkind = "table"\ndepths_m = [0.0, 25.0, 50.0]\nspeeds_m_s = [1500.0, 1000.0, 500.0]\n')
    cfg = load_config(p)
    with pytest.raises(ConfigError, match="extrapolated beyond its nodes"):
        environment_from_config(cfg)


def test_run_folder_stays_inside_output_dir(tmp_path):
    import dataclasses

    from acoustix.experiments.config import default_config
    from acoustix.experiments.runner import resolve_run_dir

    cfg = dataclasses.replace(default_config(), name="../../escape")
    with pytest.raises(AcoustixError, match="plain folder name"):
        resolve_run_dir(cfg, None)
