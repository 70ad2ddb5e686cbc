"""The options several ``troughscan`` subcommands share, so each is spelt and documented once."""

from __future__ import annotations

import argparse

#: The study-configuration section each subcommand takes its defaults from (``--config``).
CONFIG_SECTIONS = {"register": "registration", "inspect": "inspection", "focus": "focus"}

UNITS = ("m", "mm")


def add_out(p: argparse.ArgumentParser, help: str = "output directory", metavar: str | None = None) -> None:
    """``--out`` (required): where the subcommand writes."""
    p.add_argument("--out", required=True, metavar=metavar, help=help)


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress and no summary on the terminal."""
    p.add_argument("--quiet", action="store_true")


def add_units(p: argparse.ArgumentParser, what: str = "the cloud file") -> None:
    """``--units {m,mm}``: units of an input file (default metres)."""
    p.add_argument("--units", choices=UNITS, default=None, help=f"units of {what} (default metres)")


def add_seed(p: argparse.ArgumentParser, default: int | None = 0, help: str | None = None) -> None:
    """``--seed N``: the random seed."""
    p.add_argument("--seed", type=int, default=default, help=help)


def add_resolution(p: argparse.ArgumentParser, default: int | None, help: str) -> None:
    """``--resolution K``: the scanner resolution 1/K."""
    p.add_argument("--resolution", type=int, default=default, help=help)


def add_config(p: argparse.ArgumentParser, help: str) -> None:
    """``--config FILE.toml``: a study configuration (:mod:`troughscan.report.config`)."""
    p.add_argument("--config", metavar="FILE.toml", help=help)


def add_config_section(p: argparse.ArgumentParser, command: str) -> None:
    """``--config FILE.toml`` for a stage subcommand: defaults from its section of the study configuration."""
    add_config(p, help=f"study configuration: defaults from its [{CONFIG_SECTIONS[command]}] table")


def float_list(text: str) -> tuple[float, ...]:
    """An argparse ``type``: comma-separated numbers, e.g. ``5.8,5.0,-1``."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values
