"""The console script: help, demo."""

import json


def test_help_lists_subcommands(cli):
    res = cli("--help")
    assert res.returncode == 0
    for command in ("demo", "run", "validate"):
        assert command in res.stdout


def test_no_command_prints_help_and_fails(cli):
    res = cli()
    assert res.returncode == 2
    assert "commands" in res.stdout


def test_demo_runs_and_writes_a_run_folder(tmp_path, cli):
    res = cli("demo", "--out", str(tmp_path / "d"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "stages:" in res.stdout and "[x] localisation" in res.stdout  # every stage is listed
    assert "eigenrays at receiver (range 150 m, depth 30 m)" in res.stdout
    assert "full chain at receiver (range 150 m, depth 30 m)" in res.stdout
    run = tmp_path / "d"
    for name in ("config.toml", "run.json", "summary.json", "results.csv", "delays.png", "chain.json", "chain_eigenrays.png",
                 "chain_received.png", "chain_correlation.png", "chain_cost_surface.png"):
        assert (run / name).is_file(), name
    chain = json.loads((run / "chain.json").read_text())
    g = chain["gradient"]
    assert g["converged"] and abs(g["e_r_m"]) < 0.05 and abs(g["e_z_m"]) < 0.05  # waveform -> peaks -> position
    assert chain["exhaustive"]["converged"] and abs(chain["exhaustive"]["e_r_m"]) < 5
    meta = json.loads((run / "run.json").read_text())
    assert meta["status"] == "complete"
    assert {"acoustix_version", "git_commit", "jax_version", "jax_backend", "stages_s"} <= set(meta)
    assert meta["stages_s"]["compute_s"] > 0
    # run.json lists every file of the run folder, every figure, and times every stage of the demo
    files = sorted(p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file())
    assert meta["files"] == files
    assert {"delays.png", "chain_eigenrays.png", "chain_received.png", "chain_correlation.png", "chain_cost_surface.png"} == set(meta["figures"])
    st = meta["stages_s"]
    for key in ("startup_s", "setup_s", "compute_s", "assemble_s", "figures_s", "job_total_s", "example_receiver_s", "chain_s",
                "chain_eigenrays_s", "chain_localisers_s", "chain_figures_s", "total_s"):
        assert st[key] >= 0, key
    assert st["total_s"] >= st["job_total_s"] + st["chain_s"] + st["chain_figures_s"]


def test_help_and_version_do_not_import_jax():
    """``acoustix --help`` / ``--version`` answer without JAX (or numpy): building every command's
    parser imports no job module."""
    import subprocess
    import sys

    import acoustix

    code = ("import sys; from acoustix.cli.main import main\n"
            "try:\n    main([sys.argv[1]])\nexcept SystemExit as e:\n    assert e.code == 0, e.code\n"
            "heavy = sorted(m for m in ('jax', 'numpy', 'acoustix.experiments.jobs') if m in sys.modules)\n"
            "print('HEAVY', heavy)")
    for flag in ("--help", "--version"):
        res = subprocess.run([sys.executable, "-c", code, flag], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        assert res.stdout.strip().splitlines()[-1] == "HEAVY []", res.stdout
    res = subprocess.run([sys.executable, "-m", "acoustix", "--version"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == f"acoustix {acoustix.__version__}"


def test_run_help_lists_the_jobs(cli):
    res = cli("run", "--help")
    assert res.returncode == 0, res.stderr
    for job in ("arrivals:", "signal_study:", "localise:"):
        assert job in res.stdout


def test_a_named_command_builds_only_its_parser_with_the_same_parse():
    """A command line naming its command first builds that command's sub-parser only (the other
    command modules stay unimported) and parses as the full parser does, help text included."""
    import subprocess
    import sys

    code = ("import sys; from acoustix.cli.main import build_parser, COMMANDS\n"
            "argv = ['arrivals', 'a.env', '--json', 'o.json', '--max-arrivals', '8']\n"
            "one = build_parser('arrivals')\n"
            "print(sorted(m for m in sys.modules if m.startswith('acoustix.cli.') and m != 'acoustix.cli.main'))\n"
            "assert vars(one.parse_args(argv)) == vars(build_parser().parse_args(argv))\n"
            "sub = lambda p: p._subparsers._group_actions[0].choices['arrivals'].format_help()\n"
            "assert sub(one) == sub(build_parser())\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "['acoustix.cli.arrivals']"
