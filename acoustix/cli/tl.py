"""``acoustix tl ENV_OR_CONFIG [--shd OUT.shd] [--plot tl.png]``: transmission loss on the receiver grid."""

from __future__ import annotations

from pathlib import Path

# Knot memory of the tracer is n_steps x ray_chunk states: cap the step budget (rays still travelling
# then stop there, as Bellhop's rays stop at its MaxN steps).
MAX_TL_STEPS = 16000


def add_parser(sub) -> None:
    p = sub.add_parser("tl", help="transmission loss (coherent / incoherent / semi-coherent beam sums) of a Bellhop .env or an acoustix config")
    p.add_argument("input", type=Path, help="a Bellhop 2-D .env file or an acoustix config (.toml)")
    p.add_argument("--shd", type=Path, help="write the field as a Bellhop .shd file")
    p.add_argument("--plot", type=Path, help="write a TL image here (PNG)")
    p.add_argument("--npz", type=Path, help="write tl_db, pressure, depths and ranges as .npz")
    p.add_argument("--coherence", choices=("coherent", "incoherent", "semicoherent"),
                   help="default: the .env run type (C, I, S), else coherent")
    p.add_argument("--beam", choices=("hat", "gaussian"), help="default: the .env beam type (G: hat, B: gaussian), else hat")
    p.add_argument("--step-m", type=float, default=0.0, help="tracer step (default: the longest of the file's step, a tenth of the water depth and the step the profile's "
                   "ray curvature allows, acoustix.tl.smooth_step_m)")
    p.set_defaults(func=_main)


def tl_step_m(step_m: float, env, max_range_m: float) -> float:
    """Tracer step (m) for TL: the longest of the file's step, a tenth of the shallowest water depth
    (Bellhop's default step) and :func:`acoustix.tl.smooth_step_m` (the step the profile's ray
    curvature allows at this frequency and range; the whole range in isovelocity water; along the exact
    arcs of a C-linear table in float64, the arc length over which the sharpest bend turns a radian).
    RK4 with exactly located boundary and sound-speed-node events and dense output at the receiver
    ranges is exact for straight rays and 4th-order otherwise, and the arcs are exact, so Bellhop's
    fine steps buy nothing here."""
    import numpy as np

    from acoustix.tl import smooth_step_m

    depth = float(np.min(np.asarray(env.bathymetry.depth_m)))
    return max(float(step_m), depth / 10.0, smooth_step_m(env, max_range_m))


def compute_field(env, source_depth_m: float, fan_rad, depths_m, ranges_m, ds_m: float, *, beam: str = "hat",
                  coherence: str = "coherent", source_pattern=None):
    """Field of one source on the grid (host-side assembly around :func:`acoustix.tl.pressure_field`;
    the caller has set the precision): returns (PressureField, n_steps used)."""
    import jax.numpy as jnp
    import numpy as np

    from acoustix.rays.trace import steps_for
    from acoustix.tl import FieldSettings, pressure_field, trial_steps_for

    ranges_m = np.asarray(ranges_m, float)
    depths_m = np.asarray(depths_m, float)
    pos = ranges_m[ranges_m > 0]
    r_max = float(pos.max()) if pos.size else 1.0
    fan = np.asarray(fan_rad, float)
    max_angle = float(np.max(np.abs(fan)))
    n_steps = min(steps_for(env, source_depth_m, r_max, ds_m, max_angle), MAX_TL_STEPS)
    trial = trial_steps_for(env, source_depth_m, r_max, ds_m, max_angle, n_steps)
    level = None
    if source_pattern is not None:
        ang, db = source_pattern
        level = jnp.asarray(np.interp(np.degrees(fan), ang, db))
    # the core wants increasing depths and ranges: sort, then put the field back in the file's order
    oz, orr = np.argsort(depths_m, kind="stable"), np.argsort(ranges_m, kind="stable")
    f = pressure_field(env, source_depth_m, jnp.asarray(fan), jnp.asarray(depths_m[oz]), jnp.asarray(ranges_m[orr]), ds_m,
                       n_steps=n_steps, trial_steps=trial, settings=FieldSettings(beam=beam, coherence=coherence),
                       source_level_db=level)
    if not (np.all(oz == np.arange(oz.size)) and np.all(orr == np.arange(orr.size))):
        p = f.pressure[np.argsort(oz)][:, np.argsort(orr)]
        f = type(f)(p, jnp.asarray(depths_m), jnp.asarray(ranges_m), f.source_depth_m, f.frequency_hz)
    return f, n_steps


def _main(args) -> int:
    import numpy as np

    from acoustix.cli.arrivals import load_case
    from acoustix.errors import AcoustixError

    case = load_case(args.input)
    beam, coherence, pattern, title = "hat", "coherent", None, args.input.stem
    bc = case.get("bellhop")
    if bc is not None:
        beam, coherence, pattern, title = bc.beam, bc.coherence, bc.source_pattern, bc.title
        if bc.receiver_grid == "irregular":
            raise AcoustixError(f"{args.input}: acoustix tl writes rectilinear grids; use `acoustix bellhop` for an irregular grid")
    beam = args.beam or beam
    coherence = args.coherence or coherence
    if args.step_m < 0:
        raise AcoustixError(f"--step-m: expected a step > 0 m, got {args.step_m}")
    ranges = np.asarray(case["ranges_m"], float)
    ds = args.step_m or tl_step_m(case["tracer"].ds_m, case["env"], float(ranges.max()) if ranges.size else 1.0)
    sources = case.get("source_depths_m", [case["source_depth_m"]])
    fields = [compute_field(case["env"], float(zs), case["tracer"].launch_angles_rad, case["depths_m"], case["ranges_m"], ds, beam=beam,
                            coherence=coherence, source_pattern=pattern)[0] for zs in sources]
    p = np.stack([np.asarray(f.pressure) for f in fields])
    tl = np.stack([np.asarray(f.tl_db) for f in fields])
    if args.shd:
        from acoustix.io.shd import write_shd

        write_shd(args.shd, title, case["frequency_hz"], sources, case["depths_m"], case["ranges_m"], p)
    if args.npz:
        np.savez(args.npz, tl_db=tl, pressure=p, receiver_depths_m=np.asarray(case["depths_m"]),
                 receiver_ranges_m=np.asarray(case["ranges_m"]), source_depths_m=np.asarray(sources), frequency_hz=case["frequency_hz"])
    if args.plot:
        from acoustix.plotting.tl import plot_tl

        plot_tl(fields[0], env=case["env"], path=args.plot, title=f"{title} ({coherence}, {beam} beams)")
    finite = tl[np.isfinite(tl)]
    span = f"TL {finite.min():.1f}..{finite.max():.1f} dB" if finite.size else "no field"
    outs = [str(x) for x in (args.shd, args.plot, args.npz) if x]
    print(f"{len(sources)} source(s) x {len(case['depths_m'])} depths x {len(case['ranges_m'])} ranges, {coherence}, {beam} beams, "
          f"step {ds:g} m: {span}" + (" -> " + ", ".join(outs) if outs else ""))
    return 0
