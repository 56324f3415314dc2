"""``neucf sweep GRID.yaml``: NeuCF parameter sets x scenarios x seeds on Ray.

    neucf sweep grid.yaml                          # a local Ray (this machine's cores)
    neucf sweep grid.yaml --address auto           # the Ray cluster this machine belongs to
    neucf sweep grid.yaml --address HEAD:6379 --workers 64
    neucf sweep --list-params                      # the parameter names a grid may set

The grid file's format: neucf_hw/experiments/sweep_spec.py (and the README). Output: sweep.json
(every run with its parameters), tables.md (per parameter set), plots/sweep_metrics.png.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from .errors import CliError
from .lab import positive_int


def add_arguments(subparsers: Any) -> None:
    p = subparsers.add_parser("sweep", help="NeuCF parameter sweeps on Ray (local or a cluster)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grid", nargs="?", help="the grid file (YAML or JSON)")
    p.add_argument("--address", help="an existing Ray cluster: 'auto', HEAD:6379 or ray://HEAD:10001 (default: start Ray locally)")
    p.add_argument("--workers", type=positive_int, help="actors, one emulator each (default: the cluster's CPUs)")
    p.add_argument("--out", help="output folder (default: a new sub-folder of ./neucf_out)")
    p.add_argument("--force", action="store_true", help="replace the sweep an existing --out folder holds")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--list-params", action="store_true", help="print the parameter names and defaults, and exit")
    p.set_defaults(func=_handler, handler=_handler)


def _defaults() -> list[tuple[str, Any]]:
    from ..experiments.sweep_spec import parameter_names
    from ..neucf import NeuCFParams

    out = []
    for name in parameter_names():
        value: Any = NeuCFParams()
        for part in name.split("."):
            value = getattr(value, part)
        out.append((name, value))
    return out


def _output(args) -> Path:
    from ..experiments.records import fresh_out_dir
    from ..experiments.sweep import prepare_sweep_dir
    from .lab import DEFAULT_OUT_BASE

    if args.out:
        return prepare_sweep_dir(Path(args.out), args.force)
    if DEFAULT_OUT_BASE.exists() and not DEFAULT_OUT_BASE.is_dir():
        raise CliError(f"{DEFAULT_OUT_BASE} is a file: give --out DIR", 2)
    return prepare_sweep_dir(fresh_out_dir(DEFAULT_OUT_BASE, time.strftime("sweep-%Y%m%d-%H%M%S")), False)


def _summary(store) -> None:
    from ..experiments.sweep import describe_set, mean_sd

    spec = store.spec
    for set_no, overrides in enumerate(spec.sets, start=1):
        print(f"set {set_no} ({describe_set(overrides)}):")
        for ctrl in spec.controllers:
            recs = [r for r in store.records if r["param_set"] == set_no and r["controller"] == ctrl]
            cells = ", ".join(f"{m} {mean_sd([r.get(m) for r in recs])[0]:.4g}" for m in spec.metrics)
            print(f"  {ctrl:<11} {len(recs)} runs: {cells}")


def _handler(args) -> int:
    if args.list_params:
        for name, value in _defaults():
            print(f"{name} = {value}")
        return 0
    if not args.grid:
        raise CliError("give a grid file: neucf sweep GRID.yaml (see neucf sweep --help)", 2)
    from ..experiments.sweep_spec import load_sweep

    spec = load_sweep(args.grid)
    try:
        import ray  # noqa: F401
    except ImportError:
        raise CliError('neucf sweep needs Ray: pip install "neucf-hw[sweep]"', 2) from None
    if args.address:
        from ..experiments.sweep_ray import check_address

        check_address(args.address)  # a malformed address is refused before the output folder is made
    return _run(args, spec)


def _run(args, spec) -> int:
    from ..experiments.sweep import sweep_tasks
    from ..experiments.sweep_ray import ClusterLost, run_sweep
    from .lab import interrupted, output_folder, progress_bar
    from .main import _log_to_folder

    total = len(sweep_tasks(spec)) * len(spec.controllers)
    t0, out = time.perf_counter(), None
    try:
        with output_folder(args, _output) as out, _log_to_folder(out), \
                progress_bar(total, not args.no_progress) as (step, _say):
            store = run_sweep(spec, out, str(args.grid), args.address, args.workers, progress=step)
    except KeyboardInterrupt:
        raise interrupted(out, "sweep.json") from None
    except ClusterLost as exc:
        raise CliError(f"{exc} in {out}", 1) from None
    _summary(store)
    print(f"{len(store.records)} runs of {len(spec.sets)} parameter sets in {time.perf_counter() - t0:.1f} s wall; "
          f"{len(store.lost)} lost workers (their cells ran again); results in {out}/sweep.json, tables in "
          f"{out}/tables.md, plot in {out}/plots/sweep_metrics.png")
    if store.failures:
        raise CliError(f"{len(store.failures)} cell(s) failed; see 'failures' in {out}/sweep.json", 1)
    return 0

