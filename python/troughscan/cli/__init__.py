"""The ``troughscan`` command line: one subcommand per pipeline stage, one module per subcommand.

Every error ends the command with one line on stderr, ``troughscan <command>: error: <what>
(<where>)``, and a non-zero exit status (2; 130 when interrupted; 3 for an internal error);
``--debug`` prints the traceback before it.
"""

from __future__ import annotations

import argparse
import re
import sys
import traceback
import warnings

from ..allocator import reexec_with_huge_pages
from ..errors import FileFormatError, InputError, TroughscanError
from ._options import CONFIG_ALIASES, CONFIG_SECTIONS, HelpFormatter, add_config_section, add_debug

__all__ = ["CONFIG_SECTIONS", "build_parser", "main"]

#: Exit status of a refused input or a failed file operation (argparse's own for a bad option).
EXIT_ERROR = 2
#: Exit status of an error troughscan did not foresee (a bug: please report it with --debug).
EXIT_INTERNAL = 3
#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    """The ``troughscan`` parser, its subcommands in pipeline order. (The subcommands' modules, which
    import their stages, are imported here: :func:`main` re-executes itself before it builds the parser.)"""
    from . import (
        compare,
        demo,
        export,
        field,
        focus,
        inspect,
        optics,
        plan,
        register,
        report,
        run,
        simulate,
        simulate_field,
        surface,
    )

    p = argparse.ArgumentParser(prog="troughscan", description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--version", action="version", version=_version())
    add_debug(p)
    sub = p.add_subparsers(dest="command", required=True)
    plan.add_parser(sub)
    simulate.add_parser(sub)
    register.add_parser(sub)
    inspect.add_parser(sub)
    focus.add_parser(sub)
    surface.add_parser(sub)
    optics.add_parser(sub)
    compare.add_parser(sub)
    export.add_parser(sub)
    run.add_parser(sub)
    demo.add_parser(sub)
    report.add_parser(sub)
    simulate_field.add_parser(sub)
    field.add_parser(sub)
    for name in CONFIG_SECTIONS:
        add_config_section(sub.choices[name], name)
    for sp in sub.choices.values():
        sp.formatter_class = HelpFormatter
        # SUPPRESS: `troughscan --debug CMD` and `troughscan CMD --debug` both work.
        add_debug(sp, default=argparse.SUPPRESS)
    # report writes one file, not a folder: the inputs it reads are its folder options.
    sub.choices["report"].set_defaults(_input_folders=("registration", "inspection", "focus"))
    return p


def _version() -> str:
    from .. import __version__

    return f"troughscan {__version__}"


def _apply_config(parser: argparse.ArgumentParser, args: argparse.Namespace, argv) -> None:
    """Fill the options the user did not give from the ``--config`` file's section.

    A key of the section must name an option of the subcommand (its long name with ``_`` for
    ``-``, or the library keyword it stands for); an unknown key is an error, so a typo never
    silently does nothing. A value goes through the option's own parser (units, plausible range).
    """
    from ..report.config import StudyConfig

    section = CONFIG_SECTIONS[args.command]
    values = getattr(StudyConfig.load(args.config), section)
    aliases = CONFIG_ALIASES.get(args.command, {})
    given = {a.split("=")[0].lstrip("-").replace("-", "_") for a in argv if a.startswith("--")}
    given |= {aliases[g] for g in given if g in aliases}
    actions = {a.dest: a for a in _subparser(parser, args.command)._actions}
    for key, value in values.items():
        dest = aliases.get(key, key)
        if not hasattr(args, dest) or dest in ("func", "command", "config") or dest.startswith("_"):
            raise InputError("config", f"[{section}] {key!r} is not an option of `troughscan {args.command}`")
        if dest in given:
            continue
        kind = getattr(actions.get(dest), "type", None)
        if kind is not None and value is not None:
            try:
                value = kind(value if isinstance(value, (list, tuple)) else str(value))
            except (argparse.ArgumentTypeError, ValueError) as exc:
                raise InputError("config", f"[{section}] {key}: {exc}") from None
        setattr(args, dest, value)


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices[command]


def _check_output_file(args: argparse.Namespace) -> None:
    """For a subcommand writing one file (``report``): refuse an ``--out`` that is an input."""
    from ..io.run_folder import check_output_file

    folders = [getattr(args, k) for k in args._input_folders if getattr(args, k, None)]
    check_output_file(args.out, folders)


_PARTIAL = re.compile(r"\.([^/]+)\.partial-\d+")


def describe_error(exc: BaseException, args: argparse.Namespace | None = None) -> str:
    """``exc`` as one line, ``<what> (<where>)``: where is the file, or the option, concerned."""
    if isinstance(exc, FileFormatError):
        what, where = str(exc), exc.path
        if what.startswith(f"{where}: "):
            what = what[len(where) + 2 :]
    elif isinstance(exc, InputError):
        what, where = str(exc), exc.argument
        if what.startswith(f"{where}: "):
            what = what[len(where) + 2 :]
        if args is not None and hasattr(args, where) or where in ("out", "config"):
            where = "--" + where.replace("_", "-")
    elif isinstance(exc, OSError):
        what = exc.strerror or str(exc)
        names = [n for n in (exc.filename, exc.filename2) if n is not None]
        # A file inside the temporary folder is named as the folder it becomes.
        where = " → ".join(_PARTIAL.sub(r"\1", str(n)) for n in names)
    elif isinstance(exc, TroughscanError):
        what, where = str(exc), ""
    elif isinstance(exc, MemoryError):
        what, where = f"out of memory{f': {exc}' if str(exc) else ''}; try a coarser resolution or a stride", ""
    else:
        what, where = f"internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", ""
    what = " ".join(str(what).split())  # one line
    return f"{what} ({where})" if where else what


def main(argv=None) -> int:
    """Run ``troughscan``; returns the exit status: 0, 1 (the command's own "finished, but": not
    converged, a strip not fitted), 2 (an error: one line on stderr), 3 (an internal error),
    130 (interrupted)."""
    command_line = argv is None
    if command_line:  # the command itself, not a call from Python: glibc's malloc on huge pages (first
        reexec_with_huge_pages()  # thing, while only the command line's own modules are imported)
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    with warnings.catch_warnings(record=True) as deprecations:
        warnings.simplefilter("always", DeprecationWarning)
        args = parser.parse_args(argv)
    args._argv = argv
    for w in deprecations:
        print(f"troughscan {args.command}: {w.category.__name__}: {w.message}", file=sys.stderr)
    try:
        if getattr(args, "config", None) and args.command in CONFIG_SECTIONS:
            _apply_config(parser, args, argv)
        if hasattr(args, "_input_folders"):
            _check_output_file(args)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"troughscan {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if getattr(args, "debug", False):
            traceback.print_exc()
        print(f"troughscan {args.command}: error: {describe_error(exc, args)}", file=sys.stderr)
        return EXIT_ERROR if isinstance(exc, (TroughscanError, OSError, MemoryError)) else EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
