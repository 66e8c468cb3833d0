"""``acoustix localise ENV_OR_CONFIG --delays DELAYS.json [--method ...] [--unsynchronised] --json OUT.json``.

DELAYS.json is ``{"delays_s": [...]}``: delays since emission, or with an unknown common offset when
``--unsynchronised``. OUT.json holds ``solutions`` (best first, each ``{range_m, depth_m, cost,
std_range_m, std_depth_m}``), ``ambiguous``, ``converged`` and ``runtime_s`` (names kept stable); a
delay list no position explains gets ``converged: false`` and a ``message``.
"""

from __future__ import annotations

import json
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "localise",
        help="localise a receiver from observed multipath delays (gradient-refined or thesis exhaustive localiser)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("env", metavar="ENV_OR_CONFIG", help="experiment config (.toml: environment, transmitter, [localise] settings) "
                   "or a Bellhop 2-D .env (then the ray-traced eigenray delay model is used)")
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
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the result here (it is printed as well)")
    p.add_argument("--max-memory", type=float, metavar="GB", help="refuse work estimated past this memory (default: run.max_memory_gb, 8)")
    p.set_defaults(func=_main)


def load_environment(path: str):
    """(config, Bellhop case or None) behind ENV_OR_CONFIG: a TOML experiment config, or a Bellhop 2-D
    ``.env`` (its environment and source; the localiser settings are the defaults)."""
    from acoustix.experiments.config import default_config, load_config

    p = Path(path)
    if p.suffix.lower() == ".env":
        from acoustix.io.bellhop import read_env

        return default_config(), read_env(p)
    return load_config(p), None


def read_delays(path: Path) -> list:
    from acoustix.errors import AcoustixError

    from acoustix.validation import load_json

    data = load_json(path, "delays JSON")
    if not isinstance(data, dict) or "delays_s" not in data:
        raise AcoustixError(f'{path}: expected an object {{"delays_s": [...]}}, got {type(data).__name__}'
                            + (f" with keys {sorted(data)}" if isinstance(data, dict) else ""))
    return data["delays_s"]


def _main(args) -> int:
    import jax

    from acoustix.localisation.solve import localise_delays

    from acoustix.validation import check_output_file

    check_output_file(args.json, "--json")
    if args.max_memory is not None:
        from acoustix.validation import check_finite_number

        check_finite_number(args.max_memory, "--max-memory", gt=0)
    cfg, case = load_environment(args.env)
    jax.config.update("jax_enable_x64", cfg.run.precision == "float64")
    if args.wav is not None:
        from acoustix.cli.analyse import analyse_recording

        rec = analyse_recording(args.wav, cfg.signal)
        arrivals = [a for a in rec["summary"]["arrivals"] if a["amplitude_db_re_strongest"] >= -args.relative_threshold_db]
        delays = [a["delay_s"] for a in arrivals]
        where = f"{args.wav}: detected peaks"
    else:
        delays = read_delays(args.delays)
        where = f"{args.delays}: delays_s"
    result = localise_delays(cfg, delays, method=args.method, unsynchronised=args.unsynchronised, sigma_s=args.sigma, where=where,
                             bellhop_case=case, max_memory_gb=args.max_memory)
    if args.wav is not None:
        result["peaks"] = arrivals
    from acoustix.experiments.io import dumps_strict

    text = dumps_strict(result, indent=2) + "\n"
    if args.json:
        from acoustix.experiments.io import atomic_write_text

        atomic_write_text(args.json, text)
    print(text, end="")
    return 0
