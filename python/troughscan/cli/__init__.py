"""The ``troughscan`` command line: one subcommand per pipeline stage, one module per subcommand."""

from __future__ import annotations

import argparse
import sys

from ..errors import TroughscanError
from . import demo, focus, inspect, register, report, simulate
from ._options import CONFIG_SECTIONS, add_config_section

__all__ = ["CONFIG_SECTIONS", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The ``troughscan`` parser, its subcommands in pipeline order."""
    p = argparse.ArgumentParser(prog="troughscan", description=__doc__)
    p.add_argument("--version", action="version", version=_version())
    sub = p.add_subparsers(dest="command", required=True)
    simulate.add_parser(sub)
    register.add_parser(sub)
    inspect.add_parser(sub)
    focus.add_parser(sub)
    demo.add_parser(sub)
    report.add_parser(sub)
    for name in CONFIG_SECTIONS:
        add_config_section(sub.choices[name], name)
    return p


def _version() -> str:
    from .. import __version__

    return f"troughscan {__version__}"


def _apply_config(parser: argparse.ArgumentParser, args: argparse.Namespace, argv) -> None:
    """Fill the options the user did not give from the ``--config`` file's section.

    A key of the section must name an option of the subcommand (its long name with ``_`` for
    ``-``); an unknown key is an error, so a typo never silently does nothing.
    """
    from ..errors import InputError
    from ..report.config import StudyConfig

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
    """Run ``troughscan``; returns the exit status (2 on a troughscan error, 130 when interrupted)."""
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
