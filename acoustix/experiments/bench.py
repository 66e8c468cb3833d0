"""The benchmark harness: one protocol for every ``experiments/bench_<case>.py``, run by ``make bench``.

Protocol
--------
A benchmark module lists its cases and hands them to :func:`main`::

    from acoustix.experiments import bench

    def setup():            # not timed: configs, arrays, reference data
        return state
    def run(state):         # timed: one complete evaluation, blocked until done
        return jax.block_until_ready(f(state))
    def accuracy(state, out):   # optional: what accuracy the result reached (JSON-able dict)
        return {"max_abs_delay_error_us": ...}

    CASES = [bench.Case("thesis_image_arrivals", "what it measures", setup, run, accuracy=accuracy,
                        bellhop=("iso_A_2001",), ray_steps=None, params={"n_receivers": 3116})]

    if __name__ == "__main__":
        raise SystemExit(bench.main(CASES, __file__))

``python experiments/bench_x.py [--out DIR] [--case NAME] [--list]`` then runs each case in a fresh
subprocess (so "cold" includes tracing and XLA compilation from nothing, and the peak memory is that
case's own), prints one JSON document ``{"module", "benchmarks": [record, ...]}`` and, with
``--out``, writes it to ``DIR/<module>.json``; an optional ``finish(records, out_dir)`` hook writes a
module's CSVs and plots there. ``python -m acoustix.experiments.bench collect DIR`` merges every
``DIR/bench_*.json`` into ``DIR/bench.json`` (and a Markdown table ``DIR/bench.md``) and prints it.

A record holds: ``cold_s`` (first call, compile included), ``warm_s_median`` over ``n_warm`` further
calls (and all of them), ``warm_cpu_s_median`` (the process CPU seconds of those calls, all threads: the
figure a shared machine's load does not inflate), ``ray_steps_per_s`` where the case counts ray steps, ``peak_rss_mib`` (the
process's peak resident memory, ``getrusage``) beside ``setup_peak_rss_mib`` (the peak before the
first timed call, i.e. interpreter + JAX + setup), ``accuracy``, ``extra`` (a case's further figures), ``bellhop`` (the figures of the named
runs in ``timings.json``: whole-process wall seconds, median of 5 after a warm-up, on a 2-core
machine like CI's), the load average when the case started (the machine may be shared: timings are
as measured) and the JAX backend and devices.

The Bellhop timings are read from ``../shared/reference/bellhop/timings.json`` beside the checkout,
or from ``$ACOUSTIX_REFERENCE_DIR/bellhop/timings.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from acoustix.experiments.io import json_default

REPO_ROOT = Path(__file__).resolve().parents[2]
RESULT_MARK = "ACOUSTIX-BENCH-RECORD "


@dataclass(frozen=True)
class Case:
    """One benchmark case (see the module docstring for the protocol).

    Attributes:
        name: unique within the module; also the ``--case`` argument.
        what: one line saying what is measured.
        setup: () -> state, not timed.
        run: state -> output, timed; must block until the result exists (``jax.block_until_ready``).
        accuracy: (state, output) -> JSON-able dict, or None.
        ray_steps: (state, output) -> ray steps of one run, or None where rays do not apply.
        bellhop: names of runs in timings.json to report beside this case.
        params: JSON-able description of the case's size (rays, receivers, ...), copied into the record.
        n_warm: warm calls; the record gives their median.
        extra: (state, output) -> JSON-able dict of further figures (e.g. a cluster's start time),
            copied into the record as ``extra``; called after the memory peak is read.
        host_devices: start the case's process with one JAX CPU device per core
            (:func:`acoustix.parallel.request_host_devices`), for work split over devices.
    """

    name: str
    what: str
    setup: Callable[[], Any]
    run: Callable[[Any], Any]
    accuracy: Callable[[Any, Any], dict] | None = None
    ray_steps: Callable[[Any, Any], int] | None = None
    bellhop: tuple[str, ...] = ()
    params: dict = field(default_factory=dict)
    n_warm: int = 5
    extra: Callable[[Any, Any], dict] | None = None
    host_devices: bool = False


# -- measuring ------------------------------------------------------------------------------------
def peak_rss_mib() -> float:
    """Peak resident memory of this process so far (Linux reports KiB, macOS bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024) if sys.platform == "darwin" else peak / 1024


def process_cpu_s() -> float:
    """CPU seconds (user + system, all threads) this process has used so far."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def time_cold_warm(fn: Callable[[], Any], n_warm: int = 5,
                   cpu_s: list[float] | None = None) -> tuple[float, list[float], Any]:
    """Wall time of the first call (compile included) and of ``n_warm`` further calls.

    The previous call's output is dropped before each call, so a case's peak memory is one call's
    (input, output and working memory), not two outputs at once. If ``cpu_s`` is a list, the process
    CPU seconds of each warm call are appended to it (the figure a shared machine's load does not
    inflate, beside the wall time it does).

    Returns: (cold_s, warm_s [n_warm], output of the last call).
    """
    t0 = time.perf_counter()
    out = fn()
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(n_warm):
        out = None
        c0, t0 = process_cpu_s(), time.perf_counter()
        out = fn()
        warm.append(time.perf_counter() - t0)
        if cpu_s is not None:
            cpu_s.append(process_cpu_s() - c0)
    return cold, warm, out


def reference_dir() -> Path:
    """``../shared/reference`` beside the checkout, or ``$ACOUSTIX_REFERENCE_DIR``."""
    return Path(os.environ.get("ACOUSTIX_REFERENCE_DIR", REPO_ROOT.parent / "shared" / "reference"))


def bellhop_timings(runs: tuple[str, ...] | list[str], path: Path | None = None) -> dict | None:
    """The Bellhop figures of ``runs`` from timings.json: {run: {what, fortran_O1_s, fortran_O3_s,
    bellhopcxx_2_threads_s, bellhopcxx_1_thread_s, bellhopcxx_compute_ms}} (keys only where measured).

    Returns None (and the record says so) when the reference folder is absent.
    """
    path = Path(path) if path is not None else reference_dir() / "bellhop" / "timings.json"
    if not runs:
        return {}
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    out: dict[str, dict] = {}
    for run in runs:
        entry: dict[str, Any] = {}
        for key, label in (("bellhop_fortran_O1", "fortran_O1_s"), ("bellhop_fortran_O3", "fortran_O3_s")):
            for r in data.get(key, {}).get("runs", []):
                if r["run"] == run:
                    entry.setdefault("what", r["what"])
                    entry[label] = r["wall_s_median"]
        for r in data.get("bellhopcxx", {}).get("runs", []):
            # the C++ port's entry with its default 4 GiB buffer measures allocation, not tracing
            if r["run"] != run or "DEFAULT -mem" in r.get("what", ""):
                continue
            threads = str(r.get("threads", ""))
            label = "bellhopcxx_1_thread_s" if threads.startswith("1") else "bellhopcxx_2_threads_s"
            entry[label] = r["wall_s_median"]
            if "internal_ms" in r and not threads.startswith("1"):
                entry["bellhopcxx_compute_ms"] = r["internal_ms"]["run"]
        if not entry:
            raise KeyError(f"{path}: no Bellhop run named {run!r}")
        out[run] = entry
    return out


def _jax_info() -> dict:
    import jax

    return {"jax_version": jax.__version__, "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()]}


def measure(case: Case, module: str) -> dict:
    """Run one case in this process and return its record."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    t0 = time.perf_counter()
    state = case.setup()
    setup_s = time.perf_counter() - t0
    setup_peak = peak_rss_mib()
    warm_cpu: list[float] = []
    cold, warm, out = time_cold_warm(lambda: case.run(state), case.n_warm, cpu_s=warm_cpu)
    warm_median = statistics.median(warm) if warm else None
    steps = case.ray_steps(state, out) if case.ray_steps else None
    peak = peak_rss_mib()  # before accuracy/extra, which may load reference data
    record = {
        "module": module,
        "case": case.name,
        "what": case.what,
        "params": case.params,
        "setup_s": setup_s,
        "cold_s": cold,
        "warm_s_median": warm_median,
        "warm_s": warm,
        "warm_cpu_s_median": statistics.median(warm_cpu) if warm_cpu else None,
        "warm_cpu_s": warm_cpu,
        "n_warm": case.n_warm,
        "ray_steps": steps,
        "ray_steps_per_s": (steps / warm_median) if (steps and warm_median) else None,
        "setup_peak_rss_mib": round(setup_peak, 1),
        "peak_rss_mib": round(peak, 1),
        "accuracy": case.accuracy(state, out) if case.accuracy else None,
        "extra": case.extra(state, out) if case.extra else None,
        "bellhop": bellhop_timings(case.bellhop),
        "loadavg_1_5_15": list(load) if load else None,
        **_jax_info(),
    }
    return record


# -- accuracy against Bellhop ------------------------------------------------------------------
def load_bellhop_arrivals(name: str) -> dict | None:
    """A Bellhop arrivals file of the reference folder (``.json`` or ``.json.gz``), or None if absent."""
    import gzip

    path = reference_dir() / "bellhop" / name
    if not path.exists():
        return None
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        return json.load(f)


def bellhop_delay_errors(receivers: list[dict], delay_s, n_surface, n_bottom, launch_angle_deg) -> dict:
    """|delay - Bellhop| per eigenray, matched by (surface bounces, bottom bounces, sign of launch angle).

    Bellhop may list one eigenray as several arrivals (see the reference README); the strongest of
    each group is the one compared. Args are [n_receivers, n_paths] in Bellhop's (depth-major)
    receiver order; NaN delays (no eigenray) are skipped.

    Returns: {"paths_compared", "paths_missing_in_bellhop", "max_abs_delay_error_us", "median_abs_delay_error_us"}.
    """
    import numpy as np

    delay_s, n_surface, n_bottom, launch = (np.asarray(a) for a in (delay_s, n_surface, n_bottom, launch_angle_deg))
    errors, missing = [], 0
    for i, rec in enumerate(receivers):
        best: dict[tuple, tuple[float, float]] = {}
        for a in rec["arrivals"]:
            key = (a["n_top_bounces"], a["n_bot_bounces"], a["src_angle_deg"] > 0)
            if key not in best or a["amp_abs"] > best[key][0]:
                best[key] = (a["amp_abs"], a["delay_s"])
        for k in range(delay_s.shape[1]):
            if not np.isfinite(delay_s[i, k]):
                continue
            key = (int(n_surface[i, k]), int(n_bottom[i, k]), bool(launch[i, k] > 0))
            if key in best:
                errors.append(abs(delay_s[i, k] - best[key][1]))
            else:
                missing += 1
    errors = np.asarray(errors)
    return {
        "paths_compared": int(errors.size),
        "paths_missing_in_bellhop": missing,
        "max_abs_delay_error_us": float(errors.max() * 1e6) if errors.size else None,
        "median_abs_delay_error_us": float(np.median(errors) * 1e6) if errors.size else None,
    }


# -- running a module -----------------------------------------------------------------------------
def _run_in_subprocess(file: str, case: Case, timeout_s: float) -> dict:
    cmd = [sys.executable, str(file), "--case", case.name]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"case": case.name, "what": case.what, "params": case.params, "error": f"timed out after {timeout_s:g} s"}
    sys.stderr.write(proc.stderr)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(RESULT_MARK):
            rec = json.loads(line[len(RESULT_MARK):])
            rec["process_wall_s"] = time.perf_counter() - t0
            return rec
    tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
    return {"case": case.name, "what": case.what, "params": case.params, "error": f"exit {proc.returncode}: {tail}"}


def machine_info() -> dict:
    return {
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
    }


def main(cases: list[Case], file: str, finish: Callable[[list[dict], Path | None], list[str]] | None = None,
         argv: list[str] | None = None) -> int:
    """Command line of a benchmark module (see the module docstring)."""
    module = Path(file).stem
    p = argparse.ArgumentParser(prog=Path(file).name, description=(sys.modules["__main__"].__doc__ or "").strip() or None)
    p.add_argument("--out", type=Path, help="write <module>.json (and the module's CSVs/plots) into this folder")
    p.add_argument("--case", help="run only this case, in this process (what each subprocess does)")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds per case subprocess (default %(default)s)")
    args = p.parse_args(argv)
    names = [c.name for c in cases]
    if len(set(names)) != len(names):
        raise ValueError(f"{module}: case names must be unique, got {names}")
    if args.list:
        for c in cases:
            print(f"{c.name}: {c.what}")
        return 0
    if args.case:
        by_name = {c.name: c for c in cases}
        if args.case not in by_name:
            print(f"{module}: no case {args.case!r}; cases: {', '.join(names)}", file=sys.stderr)
            return 2
        # XLA flags as every acoustix command and enable_compilation_cache() set them (before JAX starts)
        from acoustix.cache import request_fast_cpu_compiles

        request_fast_cpu_compiles()
        if by_name[args.case].host_devices:
            from acoustix.parallel import request_host_devices

            request_host_devices()
        print(RESULT_MARK + json.dumps(measure(by_name[args.case], module), default=json_default), flush=True)
        return 0
    records = []
    for case in cases:
        print(f"[{module}] {case.name} ...", file=sys.stderr, flush=True)
        records.append(_run_in_subprocess(file, case, args.timeout))
    doc = {"module": module, "machine": machine_info(), "benchmarks": records}
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        if finish is not None:
            doc["files"] = [str(Path(f).name) for f in finish(records, args.out)]
        (args.out / f"{module}.json").write_text(json.dumps(doc, indent=2, default=json_default) + "\n")
    elif finish is not None:
        finish(records, None)
    print(json.dumps(doc, indent=2, default=json_default))
    return 1 if any("error" in r for r in records) else 0


# -- collecting -----------------------------------------------------------------------------------
def _fmt(v, spec: str) -> str:
    return "" if v is None else format(v, spec)


def markdown_table(records: list[dict]) -> str:
    """One row per case: cold, warm, ray steps/s, peak memory, the headline accuracy, Bellhop."""
    rows = ["| module | case | cold (s) | warm median (s) | warm CPU (s) | ray steps/s | peak RSS (MiB) | accuracy | Bellhop (s) |",
            "|---|---|---|---|---|---|---|---|---|"]
    for r in records:
        if "error" in r:
            rows.append(f"| {r.get('module', '')} | {r['case']} | error: {r['error']} | | | | | | |")
            continue
        acc = "; ".join(f"{k}={_short(v)}" for k, v in (r.get("accuracy") or {}).items())
        bh = []
        for run, e in (r.get("bellhop") or {}).items():
            parts = [f"O1 {e['fortran_O1_s']}" if "fortran_O1_s" in e else "", f"O3 {e['fortran_O3_s']}" if "fortran_O3_s" in e else "",
                     f"cxx {e['bellhopcxx_2_threads_s']}" if "bellhopcxx_2_threads_s" in e else ""]
            bh.append(f"{run}: " + ", ".join(x for x in parts if x))
        rows.append(
            f"| {r['module']} | {r['case']} | {_fmt(r['cold_s'], '.4g')} | {_fmt(r['warm_s_median'], '.4g')} | "
            f"{_fmt(r.get('warm_cpu_s_median'), '.4g')} | {_fmt(r.get('ray_steps_per_s'), '.3g')} | {_fmt(r['peak_rss_mib'], '.0f')} | {acc} | {'; '.join(bh)} |"
        )
    return "\n".join(rows) + "\n"


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def collect(folder: Path) -> dict:
    """Merge ``folder/bench_*.json`` into ``folder/bench.json`` and ``folder/bench.md``."""
    folder = Path(folder)
    modules = []
    records = []
    for f in sorted(folder.glob("bench_*.json")):
        doc = json.loads(f.read_text())
        modules.append({"module": doc["module"], "files": doc.get("files", [])})
        records.extend(dict(r, module=doc["module"]) for r in doc["benchmarks"])
    merged = {
        "machine": machine_info(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "bellhop_timings_file": str(reference_dir() / "bellhop" / "timings.json"),
        "modules": modules,
        "benchmarks": records,
    }
    (folder / "bench.json").write_text(json.dumps(merged, indent=2) + "\n")
    (folder / "bench.md").write_text(markdown_table(records))
    return merged


def _cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m acoustix.experiments.bench")
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="merge DIR/bench_*.json into DIR/bench.json (+ bench.md) and print it")
    c.add_argument("folder", type=Path)
    args = p.parse_args(argv)
    merged = collect(args.folder)
    print(json.dumps(merged, indent=2))
    print(markdown_table(merged["benchmarks"]), file=sys.stderr)
    return 1 if any("error" in r for r in merged["benchmarks"]) else 0


if __name__ == "__main__":
    raise SystemExit(_cli())
