"""Seeded, time-bounded fuzz of every CLI entry point with generated bad input.

Each case is built to be invalid (a config value outside its schema bounds or of the wrong type, a
mutated Bellhop ``.env``, a delays JSON that cannot be a delay list, a damaged WAV header, a bad
flag value) and is run in-process through :func:`acoustix.cli.main.main`; every one must exit 2
with exactly one ``error:`` line and no traceback, and answer quickly. The cases stop at
``FUZZ_BUDGET_S`` seconds (each process start would import JAX, hence in-process).
"""

from __future__ import annotations

import json
import random
import struct
import time
import typing

import pytest

from tests.conftest import reference_dir

FUZZ_BUDGET_S = 30.0
SEED = 17

BAD_FLOATS = ["nan", "inf", "-inf", "-1e400", "1e400"]


def _one_line(rc, out, err, case):
    assert "Traceback" not in err, (case, err[-3000:])
    assert rc == 2, (case, rc, out[-500:], err[-1500:])
    errors = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(errors) == 1, (case, err[-1500:])


def _config_cases(rng: random.Random):
    from acoustix.experiments import schema
    from acoustix.experiments.config import Config

    leaves = schema.leaf_paths(Config)
    names = sorted(leaves)
    while True:
        path = rng.choice(names)
        tp, meta = leaves[path]
        bad: list[str] = ['"a string"', "true", "[1, 2]", "{ x = 1 }"] if tp in (int, float) else ["12", "[1]", '"no-such-choice"']
        if tp in (int, float):
            bad += ["nan", "inf", "-inf"] if tp is float else ["1.5", "2.0e3"]
            for name, delta in (("ge", -1), ("gt", 0), ("le", 1), ("lt", 0)):
                b = meta.get(name)
                if b is not None:
                    v = b + delta * max(1, abs(b)) if delta else b
                    bad.append(repr(int(v)) if tp is int and float(v).is_integer() else repr(float(v)))
        if tp is bool:
            bad = ["1", '"yes"']
        if tp is str and not meta.get("choices") and path != "name":
            continue
        if path == "name":
            bad = ['"../../escape"', '"/abs/name"', '""', '".hidden"', '"a\\u0000b"']
        if typing.get_origin(tp) is typing.Literal:
            bad = ['"garbage"', "3", "[]"]
        value = rng.choice(bad)
        *table, key = path.split(".")
        head = f"[{'.'.join(table)}]\n" if table else ""
        yield "validate", f"{head}{key} = {value}\n", f"{path} = {value}"


def _axis_cases(rng: random.Random):
    forms = ["{ start = 50.0, stop = 10.0, step = 1.0 }", "{ start = 0.0, stop = 100.0, step = 0.0 }",
             "{ start = 0.0, stop = 100.0, step = 1e-9 }", "{ start = 0.0, stop = 1e308, step = 1e-308 }",
             "{ start = 0.0, stop = 1.0, num = 0 }", "{ start = 0.0, stop = 1.0, num = 1000000000000 }", "[]",
             "{ start = 0.0 }", "[1.0, nan]", '["x"]']
    whole = ['name = "../../escape"\n', 'name = "/abs/name"\n', 'name = ""\n', 'name = ".hidden"\n', 'name = "a/b"\n',
             '[run]\nchunk_size = 0\n', '[run]\nmax_memory_gb = nan\n', '[output]\ndir = 5\n', 'sweep = 3\n',
             '[sweep]\n"source.depth_m" = [150.0]\n', '[sweep]\nnope = [1]\n', "x = \n", "[[[", '[environment.ssp]\nkind = "table"\n'
             'depths_m = [0.0, 50.0, 40.0]\nspeeds_m_s = [1500.0, 1500.0, 1500.0]\n']
    while True:
        if rng.random() < 0.5:
            text = rng.choice(whole)
            yield "validate", text, text.strip()[:40]
            continue
        key = rng.choice(["ranges_m", "depths_m"])
        yield "validate", f"[receivers]\n{key} = {rng.choice(forms)}\n", key


ENV_TOKENS = ["nan", "-5", "0", "1e400", "-1e9", "abc", "'", "1e8"]


def _env_cases(rng: random.Random, tmp_path):
    base = (reference_dir() / "bellhop" / "iso_rays.env").read_text().splitlines()
    delays = tmp_path / "bad_delays.json"
    delays.write_text('{"delays_s": "not a list"}')
    i = 0
    while True:
        lines = list(base)
        kind = rng.random()
        if kind < 0.7:
            ln = rng.randrange(1, len(lines))
            toks = lines[ln].split("!")[0].split()
            num = [k for k, t in enumerate(toks) if t.replace(".", "").replace("-", "").replace("/", "").isdigit()]
            if not num:
                continue
            k = rng.choice(num)
            toks[k] = rng.choice(ENV_TOKENS)
            lines[ln] = " ".join(toks)
            what = f"line {ln + 1} -> {' '.join(toks)}"
        elif kind < 0.85:
            cut = rng.randrange(0, len(lines))
            lines = lines[:cut]
            what = f"truncated at line {cut}"
        else:
            lines[rng.randrange(len(lines))] = "\udcff\udcfe"
            what = "non-UTF-8 line"
        p = tmp_path / f"fuzz{i}.env"
        i += 1
        p.write_bytes("\n".join(lines).encode("utf-8", "surrogateescape") + b"\n")
        # a valid mutation reaches the delays, which are always bad: either way one clear line
        yield ("localise", str(p), "--delays", str(delays)), what


def _json_cases(rng: random.Random, tmp_path):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("")
    bodies = ['{"delays_s": ' + "[" * 100000 + "]" * 100000 + "}", '{"delays_s": [1' + "0" * 400 + ", 0.1, 0.2]}",
              '{"delays_s": [1' + "0" * 5000 + "]}", '{"delays_s": [NaN, 0.1, 0.2, 0.3]}', '{"delays_s": [Infinity, 1, 2, 3]}',
              '{"delays_s": [1e400, 0.1, 0.2, 0.3]}', '{"delays_s": [0.1, 0.2]}', '{"delays_s": []}', "[0.1, 0.2, 0.3]",
              '{"delays": [0.1, 0.2, 0.3]}', '{"delays_s": [0.1, -0.2, 0.3]}', '{"delays_s": [0.1, "x", 0.3]}',
              '{"delays_s": [true, 0.2, 0.3]}', "", "{", "\ufeff{}", '{"delays_s": [0.1, 0.2, null]}']
    i = 0
    while True:
        p = tmp_path / f"d{i}.json"
        i += 1
        body = rng.choice(bodies)
        if rng.random() < 0.2:
            p.write_bytes(b"\xff\xfe" + body.encode()[:20])
        else:
            p.write_text(body)
        yield ("localise", str(cfg), "--delays", str(p)), body[:40]


def _wav_cases(rng: random.Random, tmp_path):
    def header(channels=1, rate=100000, bits=16, fmt=1, data=2000):
        block = channels * bits // 8
        return (b"RIFF" + struct.pack("<I", 36 + data) + b"WAVE" + b"fmt " + struct.pack("<IHHIIHH", 16, fmt, channels, rate, rate * block,
                                                                                           block, bits)
                + b"data" + struct.pack("<I", data))
    variants = [header(channels=0), header(rate=0), header(bits=7), header(fmt=99), header(bits=0), b"RIFF", b"",
                b"RIFF\x00\x00\x00\x00WAVEfmt ", header()[:30], b"not a wav at all"]
    i = 0
    while True:
        p = tmp_path / f"w{i}.wav"
        i += 1
        p.write_bytes(rng.choice(variants))
        yield ("analyse", str(p), "--no-figures", "--out", str(tmp_path / "wout")), p.read_bytes()[:16]


def _flag_cases(rng: random.Random, tmp_path):
    wav = tmp_path / "ok.wav"
    import numpy as np
    from scipy.io import wavfile

    wavfile.write(wav, 100000, (0.1 * np.random.default_rng(0).standard_normal(2000)).astype(np.float32))
    cfg = tmp_path / "flags.toml"
    cfg.write_text("")
    delays = tmp_path / "ok.json"
    delays.write_text('{"delays_s": [0.1, 0.11, 0.12, 0.13]}')
    analyse_float = ["--sample-rate", "--symbol-s", "--freq-one-hz", "--freq-zero-hz", "--clock-hz", "--threshold-db", "--min-separation-s"]
    while True:
        which = rng.random()
        if which < 0.35:
            flag = rng.choice(analyse_float)
            value = rng.choice(BAD_FLOATS + {"--threshold-db": [], "--min-separation-s": ["-1"]}.get(flag, ["-1", "0"]))
            yield ("analyse", str(wav), "--no-figures", "--out", str(tmp_path / "aout"), flag, value), f"{flag} {value}"
        elif which < 0.5:
            flag, value = rng.choice([("--max-peaks", "0"), ("--max-peaks", "-3"), ("--n-chips", "0"), ("--n-chips", "-1"),
                                      ("--member", "-1"), ("--taps", "1"), ("--taps", "5,5"), ("--taps", "x"), ("--channel", "9"),
                                      ("--code", "nope"), ("--n-chips", "1000000000")])
            yield ("analyse", str(wav), "--no-figures", "--out", str(tmp_path / "aout"), flag, value), f"{flag} {value}"
        elif which < 0.7:
            args = rng.choice([["mls", "--taps", "33,1"], ["mls", "--taps", "0"], ["mls", "--n-chips", "0"], ["mls", "--n-chips", "-5"],
                               ["mls", "--n-chips", "100000000000"], ["mls", "--taps", "32,22,2,1"], ["mls", "--seed", "000"],
                               ["mls", "--seed", "00000"], ["gold", "--degree", "4"], ["kasami", "--taps", "24,7,2,1"],
                               ["kasami", "--taps", "5,2"], ["square", "--n-chips", "0"], ["mls", "--taps", "4,3,2,1"]])
            yield ("sequence", *args), " ".join(args)
        elif which < 0.85:
            args = rng.choice([["--scheduler", "garbage"], ["--scheduler", "tcp://host:0"], ["--scheduler", "tcp://h:99999"],
                               ["--workers", "0"], ["--workers", "-2"], ["--workers", "100000"], ["--max-memory", "nan"],
                               ["--max-memory", "-1"], ["--max-hours", "0"], ["--host", "0.0.0.0"], ["--dashboard", ":8787"],
                               ["--scheduler", "tls://h:1"], ["--workers", "1", "--tls-cert", "x.pem"]])
            yield ("run", str(cfg), *args), " ".join(args)
        else:
            flag, value = rng.choice([("--sigma", "nan"), ("--sigma", "inf"), ("--sigma", "-1"), ("--sigma", "0"), ("--max-memory", "nan"),
                                      ("--method", "other")])
            yield ("localise", str(cfg), "--delays", str(delays), flag, value), f"{flag} {value}"


def test_fuzz_every_entry_point(tmp_path, capsys, monkeypatch):
    from acoustix.cli.main import main

    monkeypatch.chdir(tmp_path)
    rng = random.Random(SEED)
    gens = {
        "config": _config_cases(rng), "axis": _axis_cases(rng), "env": _env_cases(rng, tmp_path), "json": _json_cases(rng, tmp_path),
        "wav": _wav_cases(rng, tmp_path), "flags": _flag_cases(rng, tmp_path),
    }
    if not (reference_dir() / "bellhop" / "iso_rays.env").exists():
        del gens["env"]  # the .env cases mutate a reference file; without the reference data the rest still run
    counts = dict.fromkeys(gens, 0)
    start = time.perf_counter()
    n = 0
    while time.perf_counter() - start < FUZZ_BUDGET_S and n < 600:
        name = list(gens)[n % len(gens)]
        item = next(gens[name])
        if name in ("config", "axis"):
            cmd, text, what = item
            p = tmp_path / f"c{n}.toml"
            p.write_text(text)
            argv, case = [cmd, str(p)], f"{name}: {what}"
        else:
            argv, what = item
            argv, case = list(argv), f"{name}: {what!r}"
        t0 = time.perf_counter()
        from tests.hostile.conftest import fresh_log_handlers

        fresh_log_handlers()
        capsys.readouterr()
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
        out, err = capsys.readouterr()
        _one_line(rc, out, err, case)
        assert time.perf_counter() - t0 < 20, (case, "slow to refuse")
        counts[name] += 1
        n += 1
    assert all(c >= 5 for c in counts.values()), counts
