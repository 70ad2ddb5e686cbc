"""``troughscan field FIELD --out D``: every collector of a solar field through ``troughscan run`` on
a Dask cluster, resumable, ranked in one report (:mod:`troughscan.field`).

D holds ``collectors/<id>/`` (each a ``troughscan run`` folder: its own ``report.html``), and
``field.json``, ``field.csv`` and ``field.html`` (the field map coloured by optical loss, RMS slope
deviation and mean Δx; the collectors ranked by optical loss; the distributions; the failures).
A re-run into D skips the collectors already done on the same inputs and options.
"""

from __future__ import annotations

import argparse

from ._options import add_out, add_quiet, count


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan field FIELD --out D …`` to argparse ``subparsers``."""
    p = subparsers.add_parser(
        "field",
        help="a whole solar field: every collector through `run` on Dask, ranked in one report",
        description="Run `troughscan run` for every collector of FIELD (a FIELD.toml, a folder holding one, or a "
        "folder of campaign folders), one Dask task per collector on a local cluster of worker processes or on "
        "--scheduler's cluster. D keeps each collector's run folder under collectors/<id>/; a re-run skips those "
        "done on the same inputs and options. A collector's failure is recorded and does not stop the others.",
    )
    p.add_argument("field", metavar="FIELD", help="FIELD.toml, a folder holding it, or a folder of campaign folders")
    add_out(p, metavar="D", help="the field's folder (new, or an earlier field run's to resume)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument(
        "--workers",
        type=count(1),
        default=None,
        metavar="N",
        help="worker processes of the local cluster (default: the cores)",
    )
    p.add_argument(
        "--memory-limit",
        default="auto",
        metavar="SIZE",
        help="memory per local worker, e.g. 6GB; a worker above it is restarted and its collector retried",
    )
    p.add_argument(
        "--threads",
        type=count(1),
        default=None,
        metavar="T",
        help="native (Rust, BLAS) threads of each local worker (default: the cores // --workers)",
    )
    p.add_argument(
        "--verify-inputs",
        action="store_true",
        help="hash every file of the collectors already done again (default: only those whose size or "
        "modification time changed)",
    )
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan field``; returns 0 when every collector was measured and converged, 1 otherwise
    (the results are written, with the failures in them)."""
    from ..field import run_field
    from ..field.cluster import memory_limit_bytes

    memory_limit_bytes(args.memory_limit)  # refused before the cluster starts
    result = run_field(
        args.field,
        args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        threads=args.threads,
        memory_limit=args.memory_limit,
        verify_inputs=args.verify_inputs,
        progress=not args.quiet,
    )
    c = result.counts()
    if not args.quiet:
        for s in result.failures:
            print(f"{s['id']}: failed: {s['error']}")
        for s in result.measured[:5]:
            print(
                f"#{s['rank']} {s['id']}: Δγ = {s['optical_loss']:+.4f}, SDx {s['sdx_rms_mrad']:.2f} mrad, "
                f"mean Δx {_mm(s['mean_delta_x_mm'])}"
            )
        print(
            f"{c['total']} collectors: {c['ok']} measured, {c['not converged']} not converged, {c['failed']} failed, "
            f"{c['skipped']} already done; {result.workers} worker(s), {result.seconds:.0f} s → {args.out}/field.html"
        )
    return 0 if c["ok"] == c["total"] else 1


def _mm(v) -> str:
    return "—" if v is None else f"{v:+.2f} mm"
