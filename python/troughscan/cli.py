"""The ``troughscan`` command line: one subcommand per pipeline stage."""

from __future__ import annotations

import argparse
import sys
import time

from .errors import TroughscanError


def _simulate(args) -> int:
    from .progress import progress_bar
    from .scanner import Scanner
    from .simulate import simulate_campaign

    scanner = Scanner.focus3d_120s(resolution=args.resolution, quality=args.quality)
    t0 = time.perf_counter()
    with progress_bar(12, "scanning", not args.quiet) as bar:
        sim = simulate_campaign(load=args.load, scanner=scanner, seed=args.seed, progress=bar)
    t1 = time.perf_counter()
    path = sim.write(args.out, truth=args.truth)
    if not args.quiet:
        n = sum(len(s) for s in sim.scans)
        print(f"{len(sim.scans)} scans, {n:,} points, simulated in {t1 - t0:.1f} s, written in "
              f"{time.perf_counter() - t1:.1f} s → {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="troughscan", description=__doc__)
    p.add_argument("--version", action="version", version=_version())
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate the paper's 12-station scan campaign")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--load", choices=("gravity", "torsion"), default="gravity")
    s.add_argument("--resolution", type=int, default=8, help="scanner resolution 1/K (default 8)")
    s.add_argument("--quality", type=int, default=4, help="scanner quality (default 4)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--truth", action="store_true", help="also write per-point ground truth properties")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_simulate)

    try:
        from .focus import add_focus_subcommand
    except ImportError:  # pragma: no cover
        pass
    else:
        add_focus_subcommand(sub)
    from .inspection import add_inspect_subcommand

    add_inspect_subcommand(sub)
    return p


def _version() -> str:
    from . import __version__

    return f"troughscan {__version__}"


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TroughscanError as exc:
        print(f"troughscan {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"troughscan {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
