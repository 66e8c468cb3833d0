"""``acoustix localise ENV_OR_CONFIG --delays DELAYS.json [--method ...] [--unsynchronised] --json OUT.json``.

DELAYS.json is ``{"delays_s": [...]}``: delays since emission, or with an unknown common offset when
``--unsynchronised``. OUT.json holds ``solutions`` (best first, each ``{range_m, depth_m, cost,
std_range_m, std_depth_m}``), ``ambiguous``, ``converged``, ``search_box`` and ``runtime_s`` (names
kept stable); a delay list no position explains gets ``converged: false`` and a ``message``. The
search box is a config's localise.search_ranges_m x search_depths_m, or for a Bellhop .env the whole
water column out to its RBOX; --search-ranges/--search-depths replace either.

``--estimate sound_speed,water_depth`` (any of sound_speed, water_depth, source_depth) estimates
those with the position: the config's (or the isovelocity, flat-bottomed .env's) environment is then
the nominal ocean (and the centre of a weak prior, --prior-std), and OUT.json gains ``environment`` ({sound_speed_m_s, std_sound_speed_m_s,
water_depth_m, std_water_depth_m, ...}) beside ``solutions``. DELAYS.json may also hold several pings
that share the ocean, ``{"pings": [{"delays_s": [...]}, ...]}``: OUT.json then holds ``pings``, one
``{solutions, converged}`` per ping in order, beside the shared ``environment`` (without --estimate,
each ping is localised on its own).
"""

from __future__ import annotations

from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "localise",
        help="localise a receiver from observed multipath delays (gradient-refined or thesis exhaustive localiser)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("env", metavar="ENV_OR_CONFIG", help="experiment config (.toml: environment, transmitter, [localise] settings) "
                   "or a Bellhop 2-D .env (then the image method where it is exact: isovelocity water over a flat bottom; "
                   "C-linear water over a flat bottom: exact closed-form ray integrals; else the ray tracer's eigenrays)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--delays", type=Path, metavar="DELAYS.json", help='JSON file {"delays_s": [...]}')
    src.add_argument("--wav", type=Path, metavar="REC.wav",
                     help="recording: matched filter with the config's [signal] code, peaks, then their delays "
                          "(since the recording's first sample; add --unsynchronised if it did not start at emission)")
    p.add_argument("--relative-threshold-db", type=float, default=15.0, metavar="DB",
                   help="with --wav: drop peaks more than DB below the strongest (code sidelobes; default 15)")
    p.add_argument("--method", choices=("gradient", "exhaustive"), default="gradient", help="localiser (default: gradient)")
    p.add_argument("--unsynchronised", action="store_true", help="delays carry an unknown emission time; estimate it jointly")
    p.add_argument("--sigma", type=float, metavar="S", help="assumed delay noise std in seconds (default: localise.sigma_s of the config)")
    p.add_argument("--search-ranges", type=_pair, metavar="R0,R1",
                   help="search ranges in m (default: localise.search_ranges_m of a config; 1 m to RBOX of a .env)")
    p.add_argument("--search-depths", type=_pair, metavar="Z0,Z1",
                   help="search depths in m (default: localise.search_depths_m of a config, else the whole water column)")
    p.add_argument("--estimate", metavar="NAMES",
                   help="estimate these environment parameters with the position: comma-separated sound_speed, water_depth, source_depth "
                        "(the config's or the .env's values are the nominal ocean; a .env must be isovelocity with a flat bottom)")
    p.add_argument("--prior-std", metavar="S1,S2,...",
                   help="with --estimate: prior std of each estimated parameter around its nominal value, in its unit (m/s, m), "
                        "'none' for no prior (default 25 m/s, 5 m, 1 m)")
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the result here (it is printed as well)")
    p.add_argument("--max-memory", type=float, metavar="GB", help="refuse work estimated past this memory (default: run.max_memory_gb, 8)")
    p.set_defaults(func=_main)


def _pair(text: str) -> tuple[float, float]:
    import argparse

    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers MIN,MAX in m, got {text!r}") from None
    return lo, hi


def load_environment(path: str):
    """(config, Bellhop case or None) behind ENV_OR_CONFIG: a TOML experiment config, or a Bellhop 2-D
    ``.env`` (its environment and source; the localiser settings are the defaults). Sets JAX's
    precision (``run.precision``) before anything is built: this is the command's entry point."""
    from acoustix.experiments.config import default_config, load_config
    from acoustix.precision import set_precision

    p = Path(path)
    if p.suffix.lower() == ".env":
        from acoustix.io.bellhop import read_env

        cfg = default_config()
        set_precision(cfg.run.precision)
        return cfg, read_env(p)
    cfg = load_config(p)
    set_precision(cfg.run.precision)
    return cfg, None


def read_pings(path: Path) -> list | None:
    """The pings of a ``{"pings": [{"delays_s": [...]}, ...]}`` file (lists of delays), or None for a
    one-ping ``{"delays_s": [...]}`` file."""
    from acoustix.errors import AcoustixError

    from acoustix.validation import load_json

    try:
        data = load_json(path, "delays JSON")
    except AcoustixError:
        return None  # read_delays reports it
    if not isinstance(data, dict) or "pings" not in data:
        return None
    pings = data["pings"]
    if not isinstance(pings, list) or not pings:
        raise AcoustixError(f'{path}: pings: expected a non-empty list of {{"delays_s": [...]}} objects, got {pings!r:.60}')
    out = []
    for i, ping in enumerate(pings):
        if not isinstance(ping, dict) or "delays_s" not in ping:
            raise AcoustixError(f'{path}: pings[{i}]: expected an object {{"delays_s": [...]}}, got {ping!r:.60}')
        out.append(ping["delays_s"])
    return out


def _prior(text: str | None, names) -> dict | None:
    from acoustix.errors import AcoustixError

    if text is None:
        return None
    parts = [t.strip() for t in text.split(",")]
    if len(parts) == 1 and parts[0].lower() == "none":
        return {n: None for n in names}
    if len(parts) != len(names):
        raise AcoustixError(f"--prior-std: expected {len(names)} values (one per --estimate name: {', '.join(names)}), got {text!r}")
    out = {}
    for n, t in zip(names, parts):
        if t.lower() == "none":
            out[n] = None
            continue
        try:
            v = float(t)
        except ValueError:
            raise AcoustixError(f"--prior-std: expected a number or 'none' for {n}, got {t!r}") from None
        if not (v > 0 and v < float("inf")):
            raise AcoustixError(f"--prior-std: expected a std > 0 for {n}, got {t!r}")
        out[n] = v
    return out


def read_delays(path: Path) -> list:
    from acoustix.errors import AcoustixError

    from acoustix.validation import load_json

    data = load_json(path, "delays JSON")
    if not isinstance(data, dict) or "delays_s" not in data:
        raise AcoustixError(f'{path}: expected an object {{"delays_s": [...]}}, got {type(data).__name__}'
                            + (f" with keys {sorted(data)}" if isinstance(data, dict) else ""))
    return data["delays_s"]


def _main(args) -> int:
    from acoustix.experiments.fix import localise_delays

    from acoustix.validation import check_output_file

    check_output_file(args.json, "--json")
    if args.max_memory is not None:
        from acoustix.validation import check_finite_number

        check_finite_number(args.max_memory, "--max-memory", gt=0)
    cfg, case = load_environment(args.env)
    if args.wav is not None:
        from acoustix.cli.analyse import analyse_recording

        rec = analyse_recording(args.wav, cfg.signal, p_fa=cfg.signal.pfa, progress=True)
        reps = rec["summary"]["repetitions"]
        if not reps:
            from acoustix.errors import AcoustixError

            raise AcoustixError(f"{args.wav}: no arrival above the CFAR threshold (false-alarm probability "
                                f"{cfg.signal.pfa:g}, the config's signal.pfa)")
        # one fix from one ping: the repetition holding the strongest arrival
        rep = max(reps, key=lambda r: r["strongest_amplitude"])
        arrivals = [a for a in rep["arrivals"] if a["amplitude_db_re_strongest"] >= -args.relative_threshold_db]
        delays = [a["delay_s"] for a in arrivals]
        where = f"{args.wav}: detected peaks (repetition {rep['index']} of {len(reps)})"
        if args.estimate is not None:
            result = _joint_or_each(args, cfg, case, None, delays, where)
            result["peaks"] = arrivals
            return _emit(args, result)
    else:
        pings = read_pings(args.delays)
        if pings is not None or args.estimate is not None:
            result = _joint_or_each(args, cfg, case, pings)
            return _emit(args, result)
        delays = read_delays(args.delays)
        where = f"{args.delays}: delays_s"
    from acoustix.progress import stage

    with stage(f"localising from {len(delays)} delays ({args.method} localiser; the first run on a machine also compiles it)"):
        result = localise_delays(cfg, delays, method=args.method, unsynchronised=args.unsynchronised, sigma_s=args.sigma, where=where,
                                 bellhop_case=case, search_ranges_m=args.search_ranges, search_depths_m=args.search_depths,
                                 max_memory_gb=args.max_memory)
    if args.wav is not None:
        result["peaks"] = arrivals
    return _emit(args, result)


def _joint_or_each(args, cfg, case, pings, delays=None, where=None) -> dict:
    """--estimate (one ping or several sharing the ocean), or several pings localised one by one."""
    from acoustix.errors import AcoustixError

    if args.estimate is None:
        from acoustix.experiments.fix import localise_delays

        each = [localise_delays(cfg, d, method=args.method, unsynchronised=args.unsynchronised, sigma_s=args.sigma,
                                where=f"{args.delays}: pings[{i}].delays_s", bellhop_case=case, search_ranges_m=args.search_ranges,
                                search_depths_m=args.search_depths, max_memory_gb=args.max_memory) for i, d in enumerate(pings)]
        return {"method": args.method, "unsynchronised": args.unsynchronised, "n_pings": len(each),
                "pings": [{k: v for k, v in e.items() if k not in ("method", "unsynchronised")} for e in each],
                "converged": all(e["converged"] for e in each)}
    from acoustix.experiments.fix_joint import localise_joint_delays, parse_estimate

    if case is not None:
        # the .env's ocean is the nominal one (and the centre of the prior); its region is searched
        from acoustix.experiments.fix_joint import bellhop_nominal_config

        cfg = bellhop_nominal_config(cfg, case, where=str(args.env))
    if args.method != "gradient":
        raise AcoustixError("--estimate: the joint estimate uses the gradient localiser; drop --method exhaustive")
    names = parse_estimate(args.estimate)
    if delays is None:
        delays = pings if pings is not None else read_delays(args.delays)
        where = f"{args.delays}: " + ("pings" if pings is not None else "delays_s")
    from acoustix.progress import stage

    prior = _prior(args.prior_std, names)
    n = len(delays) if isinstance(delays, (list, tuple)) else "the"
    what = f"{n} pings" if pings is not None else f"{n} delays"
    with stage(f"joint fix of position and {', '.join(names)} from {what} (the first run on a machine also compiles it)"):
        return localise_joint_delays(cfg, delays, names, unsynchronised=args.unsynchronised, sigma_s=args.sigma, prior_std=prior, where=where,
                                     search_ranges_m=args.search_ranges, search_depths_m=args.search_depths)


def _emit(args, result: dict) -> int:
    from acoustix.experiments.io import dumps_strict

    text = dumps_strict(result, indent=2) + "\n"
    if args.json:
        from acoustix.experiments.io import atomic_write_text

        atomic_write_text(args.json, text)
    print(text, end="")
    return 0
