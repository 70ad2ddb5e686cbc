"""The ``troughscan`` command line: one subcommand per pipeline stage."""

from __future__ import annotations

import argparse
import sys
import time

from ..errors import TroughscanError


def _simulate(args) -> int:
    from ..progress import progress_bar
    from ..scanner.instrument import Scanner
    from ..scanner.simulate import simulate_campaign

    scanner = Scanner.focus3d_120s(resolution=args.resolution, quality=args.quality)
    t0 = time.perf_counter()
    with progress_bar(12, "scanning", not args.quiet) as bar:
        sim = simulate_campaign(load=args.load, scanner=scanner, seed=args.seed, progress=bar)
    t1 = time.perf_counter()
    path = sim.write(args.out, truth=args.truth, format=args.format)
    if not args.quiet:
        n = sum(len(s) for s in sim.scans)
        print(f"{len(sim.scans)} scans, {n:,} points, simulated in {t1 - t0:.1f} s, written in "
              f"{time.perf_counter() - t1:.1f} s → {path}")
    return 0


def _demo(args) -> int:
    from ..report.config import StudyConfig
    from ..report.study import run_study

    cfg = StudyConfig.load(args.config) if args.config else StudyConfig()
    if args.seed is not None:
        cfg.seed = args.seed
    if args.quick:
        cfg.quick = True
    if args.resolution is not None:
        cfg.scanner = {**cfg.scanner, "resolution": args.resolution}
    say = (lambda msg: None) if args.quiet else (lambda msg: print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr))
    t0 = time.perf_counter()
    study = run_study(cfg, progress=say, bars=not args.quiet)
    say("writing results and report")
    path = study.write(args.out)
    if not args.quiet:
        print(f"study done in {time.perf_counter() - t0:.1f} s → {path}")
    return 0


def _report(args) -> int:
    from ..report.html import report_from_outputs

    path = report_from_outputs(args.out, registration_dir=args.registration, inspection_dir=args.inspection,
                               focus_dir=args.focus)
    if not args.quiet:
        print(f"report → {path}")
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
    s.add_argument("--format", choices=("ply", "e57"), default="ply",
                   help="ply: one file per scan (default); e57: one scans.e57 holding every station")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_simulate)

    d = sub.add_parser("demo", help="the paper's whole study on the simulated prototype, with an HTML report")
    d.add_argument("--out", required=True, help="output directory")
    d.add_argument("--resolution", type=int, default=None, help="scanner resolution 1/K (default 8; 32 with --quick)")
    d.add_argument("--seed", type=int, default=None)
    d.add_argument("--quick", action="store_true", help="coarse scans for a fast smoke run")
    d.add_argument("--config", help="study configuration (TOML); see troughscan.config")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=_demo)

    r = sub.add_parser("report", help="assemble the HTML report from register/inspect/focus outputs")
    r.add_argument("--out", required=True, help="report file (HTML)")
    r.add_argument("--registration", help="output directory of `troughscan register`")
    r.add_argument("--inspection", help="output directory of `troughscan inspect`")
    r.add_argument("--focus", help="output directory of `troughscan focus`")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=_report)

    try:
        from ..focus.strips import add_focus_subcommand
    except ImportError:  # pragma: no cover
        pass
    else:
        add_focus_subcommand(sub)
    from ..registration.register import add_register_subcommand

    add_register_subcommand(sub)
    from ..inspection.bestfit import add_inspect_subcommand

    add_inspect_subcommand(sub)
    for name in CONFIG_SECTIONS:
        sub.choices[name].add_argument("--config", metavar="FILE.toml",
                                       help=f"study configuration: defaults from its [{CONFIG_SECTIONS[name]}] table")
    return p


def _version() -> str:
    from .. import __version__

    return f"troughscan {__version__}"


#: The study-configuration section each subcommand takes its defaults from (``--config``).
CONFIG_SECTIONS = {"register": "registration", "inspect": "inspection", "focus": "focus"}


def _apply_config(parser: argparse.ArgumentParser, args: argparse.Namespace, argv) -> None:
    """Fill the options the user did not give from the ``--config`` file's section.

    A key of the section must name an option of the subcommand (its long name with ``_`` for
    ``-``); an unknown key is an error, so a typo never silently does nothing.
    """
    from ..report.config import StudyConfig
    from ..errors import InputError

    section = CONFIG_SECTIONS[args.command]
    values = getattr(StudyConfig.load(args.config), section)
    given = {a.split("=")[0].lstrip("-").replace("-", "_") for a in (argv or sys.argv[1:]) if a.startswith("--")}
    for key, value in values.items():
        if not hasattr(args, key) or key in ("func", "command", "config"):
            raise InputError("config", f"[{section}] {key!r} is not an option of `troughscan {args.command}`")
        if key not in given:
            if isinstance(value, list) and key == "z":
                value = tuple(float(v) for v in value)
            setattr(args, key, value)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "config", None) and args.command in CONFIG_SECTIONS:
            _apply_config(parser, args, argv)
        return int(args.func(args) or 0)
    except TroughscanError as exc:
        print(f"troughscan {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"troughscan {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
