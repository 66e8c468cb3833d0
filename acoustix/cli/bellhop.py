"""``acoustix bellhop FILEROOT``: a drop-in for ``bellhop.exe FILEROOT``.

Reads ``FILEROOT.env`` (and the ``.bty``, ``.ati``, ``.sbp`` files its options name) and writes what
Bellhop writes for its run type, in Bellhop's layouts: ``A``/``a`` arrivals (ASCII/binary ``.arr``),
``R`` rays and ``E`` eigenrays (``.ray``), ``C``/``S``/``I`` coherent, semi-coherent and incoherent
transmission loss (``.shd``), always with a ``.prt`` log. Every source depth is computed. Errors go to
the ``.prt`` as ``*** FATAL ERROR ***`` (where arlpy looks for them) and to stderr, exit status 2.

``acoustix bellhop --install-shim DIR`` writes an executable ``DIR/bellhop.exe`` that runs this
command, so arlpy (``arlpy.uwapm``) and MATLAB scripts that call ``bellhop.exe`` run acoustix unchanged
once ``DIR`` is on ``PATH``.
"""

from __future__ import annotations

import os
import stat
import sys
import time
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("bellhop", help="run a Bellhop 2-D .env like bellhop.exe FILEROOT (writes .arr/.ray/.shd and .prt)")
    p.add_argument("fileroot", nargs="?", type=str, help="FILEROOT (reads FILEROOT.env; FILEROOT.env is accepted too)")
    p.add_argument("--install-shim", type=Path, metavar="DIR", help="write DIR/bellhop.exe, which runs `acoustix bellhop`")
    # only a FILEROOT computes: --install-shim and the bare call (arlpy runs `bellhop.exe` without
    # arguments before every model run, to see that it exists) answer without starting JAX
    p.set_defaults(func=_main, needs_jax=lambda args: bool(args.fileroot) and not args.install_shim)


def install_shim(directory: Path) -> Path:
    """Write an executable ``bellhop.exe`` in ``directory`` running this interpreter's acoustix."""
    import acoustix

    directory.mkdir(parents=True, exist_ok=True)
    exe = directory / "bellhop.exe"
    pkg_parent = Path(acoustix.__file__).resolve().parents[1]
    exe.write_text("#!/bin/sh\n# acoustix stand-in for Bellhop (written by `acoustix bellhop --install-shim`)\n"
                   f"PYTHONPATH=\"{pkg_parent}${{PYTHONPATH:+:$PYTHONPATH}}\" exec \"{sys.executable}\" -m acoustix.cli.main bellhop \"$@\"\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return exe


def _fan(case):
    import numpy as np

    if case.n_beams == 1 or case.angle_min_deg == case.angle_max_deg:
        return np.radians(np.array([case.angle_min_deg]))
    return np.radians(np.linspace(case.angle_min_deg, case.angle_max_deg, case.n_beams))


def _prt_header(case, root: Path) -> list[str]:
    import numpy as np

    env = case.environment
    out = ["acoustix bellhop: a Bellhop 2-D stand-in (ray tracing and beam sums in JAX)", "",
           f"{case.title}", f"Frequency = {float(env.frequency_hz):g} Hz", f"RunType = '{case.run_options}'",
           f"SSP: {env.ssp.kind}; top: {env.surface.kind}; bottom: {env.bottom.kind}",
           f"Volume attenuation: {float(env.absorption_db_per_km):.6g} dB/km",
           f"Number of source depths = {len(case.source_depths_m)}: " + " ".join(f"{v:g}" for v in case.source_depths_m),
           f"Number of receiver depths = {len(case.receiver_depths_m)}", f"Number of receiver ranges = {len(case.receiver_ranges_m)}",
           f"Receiver grid: {case.receiver_grid}",
           f"Number of beams = {case.n_beams}, angles {case.angle_min_deg:g} .. {case.angle_max_deg:g} deg",
           f"Beam type: {case.beam}; step = {case.step_m:g} m; box: depth {case.zbox_m:g} m, range {case.rbox_m:g} m",
           f"Max water depth = {float(np.max(np.asarray(env.bathymetry.depth_m))):g} m"]
    out += [f"Note: {n}" for n in case.notes]
    return out + [""]


def _arrivals(case, zs: float):
    """Arrivals of one source on the receiver grid exactly as ``acoustix arrivals`` computes them for a
    file with that one source (same fan, step, budget, slots and ray stopping): depth-major records
    and the largest eigenray count."""
    import dataclasses

    import numpy as np

    from acoustix.cli.arrivals import compute
    from acoustix.experiments import build
    from acoustix.io.bellhop import arrivals_to_records

    one = dataclasses.replace(case, source_depths_m=np.array([zs]))
    tracer = build.bellhop_tracer_settings(one)
    if case.receiver_grid == "irregular":
        # Bellhop's irregular grid: receiver i at (depth i, range i), written in that order
        from acoustix.experiments.buckets import bucketed_arrivals_kwargs
        from acoustix.rays.arrivals import receiver_arrivals

        d, r = np.asarray(case.receiver_depths_m, float), np.asarray(case.receiver_ranges_m, float)
        eig, n_found = receiver_arrivals(case.environment, zs, r, d, **bucketed_arrivals_kwargs(tracer.arrivals_kwargs(), r))
        return arrivals_to_records(eig, r, d), int(np.max(np.asarray(n_found)))
    c = dict(env=case.environment, source_depth_m=zs, ranges_m=case.receiver_ranges_m, depths_m=case.receiver_depths_m,
             tracer=tracer)
    eig, n_found = compute(c)
    d, r = np.meshgrid(case.receiver_depths_m, case.receiver_ranges_m, indexing="ij")
    return arrivals_to_records(eig, r.ravel(), d.ravel()), int(np.max(np.asarray(n_found)))


def _trace_rays(case, zs: float, angles_rad, stop_range_m):
    """Trajectories of rays (launch angles [n], each stopped at its own range): list of
    (angle_deg, r, z, n_top, n_bottom)."""
    import jax.numpy as jnp
    import numpy as np

    from acoustix.rays.trace import steps_for, trace_trajectories

    angles = np.atleast_1d(np.asarray(angles_rad, float))
    if angles.size == 0:
        return []
    stop = np.broadcast_to(np.asarray(stop_range_m, float), angles.shape)
    n_steps = steps_for(case.environment, zs, float(stop.max()), case.step_m, float(np.max(np.abs(angles))))
    n_steps = min(n_steps, 100000)  # Bellhop's MaxN
    out = trace_trajectories(case.environment, zs, jnp.asarray(angles), case.step_m, n_steps, stop_range_m=jnp.asarray(stop),
                             min_boundary_amplitude=0.005)
    tr = out.trajectories
    r, z = np.asarray(tr.range_m), np.asarray(tr.depth_m)
    ns, nb = np.asarray(tr.n_surface), np.asarray(tr.n_bottom)
    rays = []
    for i in range(angles.size):
        keep = np.concatenate([[True], (np.diff(r[i]) != 0) | (np.diff(z[i]) != 0)])
        keep &= r[i] <= stop[i] + 1e-9
        rays.append((float(np.degrees(angles[i])), r[i][keep], z[i][keep], int(ns[i][keep][-1]), int(nb[i][keep][-1])))
    return rays


def run(root: Path, prt: list[str]) -> list[Path]:
    """Run ``root.env``; returns the files written (the .prt is written by the caller)."""
    import numpy as np

    from acoustix.io.bellhop import read_env
    from acoustix.precision import set_precision

    set_precision("float64")  # this command is an entry point; Bellhop files are run in float64
    case = read_env(root.with_suffix(".env"))
    prt += _prt_header(case, root)
    env = case.environment
    rd, rr = np.asarray(case.receiver_depths_m, float), np.asarray(case.receiver_ranges_m, float)
    irregular = case.receiver_grid == "irregular"
    sources = [float(v) for v in case.source_depths_m]
    written = []
    rt = case.run_type
    bottom = float(np.max(np.asarray(env.bathymetry.depth_m)))
    t0 = time.perf_counter()
    if rt in ("A", "a"):
        from acoustix.io.bellhop_out import write_arr_ascii, write_arr_binary

        per_source = []
        for zs in sources:
            recs, n_found = _arrivals(case, zs)
            per_source.append(recs)
            prt.append(f"Source depth {zs:g} m: {sum(len(x['arrivals']) for x in recs)} arrivals at {len(recs)} receivers")
            if n_found > 64:
                prt.append(f"Warning: some receivers have more than 64 eigenrays; the latest were dropped")
        path = root.with_suffix(".arr")
        (write_arr_ascii if rt == "A" else write_arr_binary)(path, float(env.frequency_hz), sources, rd, rr, per_source, irregular=irregular)
        written.append(path)
    elif rt in ("R", "E"):
        from acoustix.io.bellhop_out import write_ray

        rays = []
        for zs in sources:
            if rt == "R":
                fan = _fan(case)
                rays += _trace_rays(case, zs, fan, case.rbox_m)
            else:
                recs, _ = _arrivals(case, zs)
                ang = [np.radians(a["launch_angle_deg"]) for rec in recs for a in rec["arrivals"]]
                stop = [rec["range_m"] for rec in recs for _ in rec["arrivals"]]
                rays += _trace_rays(case, zs, ang, stop)
            prt.append(f"Source depth {zs:g} m: {len(rays)} rays so far")
        path = root.with_suffix(".ray")
        write_ray(path, case.title, float(env.frequency_hz), len(sources), rays, 0.0, bottom)
        written.append(path)
    else:
        from acoustix.cli.tl import compute_field, tl_step_m
        from acoustix.io.shd import write_shd

        ds = tl_step_m(case.step_m, env, float(np.max(rr)))
        fields = []
        for zs in sources:
            f, n_steps = compute_field(env, zs, _fan(case), rd, rr, ds, beam=case.beam, coherence=case.coherence,
                                       source_pattern=case.source_pattern)
            p = np.asarray(f.pressure)
            fields.append(np.diagonal(p)[None, :] if irregular else p)
            prt.append(f"Source depth {zs:g} m: {case.coherence} field, {case.beam} beams, tracer step {ds:g} m, step budget {n_steps}")
        path = root.with_suffix(".shd")
        write_shd(path, case.title, float(env.frequency_hz), sources, rd, rr, np.stack(fields),
                  plot_type="irregular" if irregular else "rectilin")
        written.append(path)
    prt.append(f"CPU time = {time.perf_counter() - t0:.3f} s")
    return written


def _main(args) -> int:
    from acoustix.errors import AcoustixError

    if args.install_shim:
        exe = install_shim(args.install_shim)
        print(f"wrote {exe}; put {exe.parent} on PATH to run acoustix where bellhop.exe is called")
        return 0
    if not args.fileroot:
        raise AcoustixError("bellhop: give FILEROOT (reads FILEROOT.env) or --install-shim DIR")
    root = Path(args.fileroot)
    if root.suffix == ".env":
        root = root.with_suffix("")
    from acoustix.precision import set_precision

    set_precision("float64")  # this command's entry point: before the .env becomes arrays
    prt: list[str] = []
    try:
        written = run(root, prt)
    except (AcoustixError, ValueError) as exc:
        prt += ["", " *** FATAL ERROR ***", f" {exc}"]
        _write_prt(root, prt)
        if isinstance(exc, AcoustixError):
            raise
        raise AcoustixError(str(exc)) from exc
    _write_prt(root, prt)
    if os.environ.get("ACOUSTIX_BELLHOP_QUIET") is None:
        print(" ".join(str(p) for p in written + [root.with_suffix(".prt")]))
    return 0


def _write_prt(root: Path, lines: list[str]) -> None:
    try:
        root.with_suffix(".prt").write_text("\n".join(lines) + "\n")
    except OSError:
        pass
