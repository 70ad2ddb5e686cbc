"""The options several ``troughscan`` subcommands share, so each is spelt, parsed and documented once.

Lengths (:class:`Length`) take a unit suffix — ``5cm``, ``50mm``, ``2 m``; a bare number is in the
option's unit (metres unless its name ends in ``-mm``) — and are checked against what they can mean
for a parabolic trough collector, so that ``focus --width 50`` (meant as mm, read as 50 m) is
refused at once with "did you mean 50mm?".
"""

from __future__ import annotations

import argparse
import math
import re

#: The study-configuration section each subcommand takes its defaults from (``--config``).
CONFIG_SECTIONS = {"register": "registration", "inspect": "inspection", "focus": "focus"}

#: A key of a configuration section spelt as the library's keyword, and the option it sets.
CONFIG_ALIASES = {"register": {"reference": "reference_scan"}}

UNITS = ("m", "mm")

#: Metres per unit of a length suffix.
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}

_LENGTH = re.compile(r"^\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)\s*([a-zA-Z]*)\s*$")


class HelpFormatter(argparse.HelpFormatter):
    """Help that shows every option's default: appended as ``(default: …)`` unless the help text
    already states it; flags (off unless given), positionals and required options show none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (
            "default" in text
            or action.default is argparse.SUPPRESS
            or action.required
            or not action.option_strings
            or action.nargs == 0  # a flag: off unless given
        ):
            return text
        value = "none" if action.default is None else action.default
        if isinstance(value, (tuple, list)):
            value = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
        return f"{text} (default: {value})"


def _number(v: float) -> str:
    return f"{v:g}"


class Length:
    """An argparse ``type`` for a length with an optional unit suffix, checked against its range.

    Parameters
    ----------
    what : str
        What the length is, for messages ("strip width").
    low, high : float
        Plausible range of the magnitude, in ``unit`` (``low`` may be 0).
    unit : {"m", "mm"}
        The unit of a bare number and of the returned value.
    signed : bool
        Whether a negative value is allowed (its magnitude is checked).
    """

    def __init__(self, what: str, low: float, high: float, *, unit: str = "m", signed: bool = False):
        self.what, self.low, self.high, self.unit, self.signed = what, float(low), float(high), unit, signed
        self.__name__ = "length"  # argparse names the type in its messages

    def describe(self, value: float) -> str:
        """``value`` (in :attr:`unit`) as readable text with its unit, e.g. ``5cm``, ``1.6mm``."""
        metres = value * LENGTH_UNITS[self.unit]
        u = "m" if abs(metres) >= 1 or metres == 0 else "cm" if abs(metres) >= 0.01 else "mm"
        return f"{_number(round(metres / LENGTH_UNITS[u], 9))}{u}"

    def range_text(self) -> str:
        """The accepted range as text, e.g. ``2mm…2m``."""
        sign = "±" if self.signed else ""
        low = "0" if self.low == 0 else self.describe(self.low)
        return f"{sign}{low}…{self.describe(self.high)}"

    def __call__(self, text) -> float:
        text = str(text)
        m = _LENGTH.match(text)
        if not m:
            raise argparse.ArgumentTypeError(
                f"{self.what}: expected a length such as 5cm, 50mm or 0.05 (metres), got {text!r}"
            )
        number, suffix = float(m.group(1)), m.group(2).lower()
        if suffix and suffix not in LENGTH_UNITS:
            raise argparse.ArgumentTypeError(f"{self.what}: unknown unit {m.group(2)!r} in {text!r}; use m, cm or mm")
        unit = suffix or self.unit
        value = number * LENGTH_UNITS[unit] / LENGTH_UNITS[self.unit]
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{self.what}: must be finite, got {text!r}")
        if value < 0 and not self.signed:
            raise argparse.ArgumentTypeError(f"{self.what}: must not be negative, got {text!r}")
        if self._fits(value):
            return value
        hint = next(
            (
                f"; did you mean {m.group(1)}{u}?"
                for u in ("mm", "cm", "m")
                if u != unit and self._fits(number * LENGTH_UNITS[u] / LENGTH_UNITS[self.unit])
            ),
            "",
        )
        read = f"{_number(number)} {unit}" + ("" if suffix else " (a bare number is in " + self.unit + ")")
        raise argparse.ArgumentTypeError(
            f"{self.what}: {read} is outside the plausible {self.range_text()} for a trough collector{hint}"
        )

    def _fits(self, value: float) -> bool:
        magnitude = abs(value)
        return magnitude == 0 and self.low == 0 or self.low <= magnitude <= self.high


class LengthList:
    """An argparse ``type``: comma-separated :class:`Length` values, e.g. ``5.8,5m,-100cm``."""

    def __init__(self, length: Length):
        self.length = length
        self.__name__ = "length list"

    def __call__(self, text) -> tuple[float, ...]:
        if isinstance(text, (list, tuple)):
            items = [str(v) for v in text]
        else:
            items = [v for v in str(text).split(",") if v.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"{self.length.what}: expected at least one length")
        return tuple(self.length(v) for v in items)


#: The plausible ranges of the lengths the commands take (the collector's scale: apertures of
#: ~1–10 m, focal lengths ~0.5–3 m, modules up to ~150 m long, sheet metal of a few mm).
STRIP_WIDTH = Length("strip width", 0.002, 2.0)
STRIP_CENTRE = Length("strip centre z", 0.0, 200.0, signed=True)
FOCAL_LENGTH = Length("focal length", 0.2, 10.0)
REAR_OFFSET = Length("rear offset", 0.0, 0.05)
ALIGNMENT_DISPLACEMENT = Length("alignment displacement", 0.0, 0.1, signed=True)
GATE = Length("gate", 0.005, 2.0)
UNCERTAINTY_MM = Length("measurement uncertainty", 0.01, 50.0, unit="mm")
CROP_MARGIN = Length("crop margin", 0.0, 2.0)


def seed(text) -> int:
    """An argparse ``type``: a random seed, an integer ≥ 0."""
    try:
        value = int(str(text), 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {value}")
    return value


def count(low: int = 0):
    """An argparse ``type``: an integer ≥ ``low``."""

    def parse(text) -> int:
        try:
            value = int(str(text), 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer ≥ {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be ≥ {low}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def add_out(p: argparse.ArgumentParser, help: str = "output directory", metavar: str | None = None) -> None:
    """``--out`` (required): where the subcommand writes."""
    p.add_argument("--out", required=True, metavar=metavar, help=help)


def add_overwrite(p: argparse.ArgumentParser) -> None:
    """``--overwrite``: replace an earlier run's folder at ``--out`` (never a folder of other files)."""
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier troughscan run at --out (default: refuse); a folder holding files "
        "troughscan did not write is never cleared",
    )


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress and no summary on the terminal."""
    p.add_argument("--quiet", action="store_true", help="no progress and no summary on the terminal")


def add_debug(p: argparse.ArgumentParser, default=False) -> None:
    """``--debug``: the traceback of an error, not only its one line."""
    p.add_argument("--debug", action="store_true", default=default, help="show the traceback of an error")


def add_units(p: argparse.ArgumentParser, what: str = "the cloud file") -> None:
    """``--units {m,mm}``: units of an input file (default metres)."""
    p.add_argument("--units", choices=UNITS, default=None, help=f"units of {what} (default metres)")


def add_seed(p: argparse.ArgumentParser, default: int | None = 0, help: str | None = None) -> None:
    """``--seed N``: the random seed, an integer ≥ 0."""
    p.add_argument("--seed", type=seed, default=default, metavar="N", help=help or "random seed, an integer ≥ 0")


def add_resolution(p: argparse.ArgumentParser, default: int | None, help: str) -> None:
    """``--resolution K``: the scanner resolution 1/K."""
    p.add_argument("--resolution", type=count(1), default=default, metavar="K", help=help)


def add_length(p: argparse.ArgumentParser, flag: str, length: Length, default, help: str, **kw) -> None:
    """A length option ``flag`` parsed and checked by ``length``; its help states the default and
    the accepted units."""
    shown = "none" if default is None else length.describe(default)
    unit = "mm" if length.unit == "mm" else "m"
    p.add_argument(
        flag,
        type=length,
        default=default,
        metavar="LENGTH",
        help=f"{help}; a length with unit (5cm, 50mm, 2m; bare numbers in {unit}) (default: {shown})",
        **kw,
    )


def add_reference_mesh(p: argparse.ArgumentParser) -> None:
    """``--reference MESH`` (required), ``--displacement``, ``--scale`` and ``--mesh-units``: the
    reference model and the FE displacement that deforms it
    (:func:`troughscan.io.inspection_files.read_reference_mesh`)."""
    p.add_argument(
        "--reference", required=True, metavar="MESH", help="reference mesh: PLY, STL, OBJ, OFF, Abaqus .inp, VTK/VTU"
    )
    p.add_argument(
        "--displacement",
        metavar="FILE|FIELD",
        help="nodal displacement of an FE reference: CSV of node id, ux, uy, uz, or a VTU point-data field",
    )
    p.add_argument("--scale", type=float, default=1.0, metavar="S", help="scale factor of the displacement (default 1)")
    p.add_argument(
        "--mesh-units",
        choices=UNITS,
        default=None,
        help="units of the mesh file (default: detected; an extent > 200 is taken as mm)",
    )


def crop_spec(text) -> str:
    """An argparse ``type`` for ``--crop``: ``auto``, ``none`` or six numbers ``x0,x1,y0,y1,z0,z1``
    (m, lower below upper), checked when the command line is read, before any work."""
    from ..alignment import parse_crop
    from ..errors import TroughscanError

    text = str(text)
    if text.strip().lower() in ("auto", "none"):
        return text.strip().lower()
    try:
        parse_crop(text)
    except TroughscanError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_crop(p: argparse.ArgumentParser) -> None:
    """``--crop auto|none|x0,x1,y0,y1,z0,z1`` and ``--crop-margin L``: the collector box the cloud is
    cut to once in the collector frame (:func:`troughscan.pipeline.collector_box`)."""
    from ..pipeline import CROP_MARGIN_M

    p.add_argument(
        "--crop",
        type=crop_spec,
        default="auto",
        metavar="auto|none|x0,x1,y0,y1,z0,z1",
        help="the collector box: the model's extent plus --crop-margin, cut 8 cm above the floor found in "
        "the data (auto), none, or given in the collector frame (metres)",
    )
    add_length(p, "--crop-margin", CROP_MARGIN, CROP_MARGIN_M, "margin of the automatic box around the structure")


def add_config(p: argparse.ArgumentParser, help: str) -> None:
    """``--config FILE.toml``: a study configuration (:mod:`troughscan.report.config`)."""
    p.add_argument("--config", metavar="FILE.toml", help=help)


def add_config_section(p: argparse.ArgumentParser, command: str) -> None:
    """``--config FILE.toml`` for a stage subcommand: defaults from its section of the study configuration."""
    add_config(
        p,
        help=f"study configuration: its [{CONFIG_SECTIONS[command]}] table sets the options not given (default: none)",
    )


def float_list(text: str) -> tuple[float, ...]:
    """An argparse ``type``: comma-separated numbers, e.g. ``5.8,5.0,-1``."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def parsed_options(args: argparse.Namespace) -> dict:
    """Every parsed option of ``args`` (what a run's manifest records): no internals."""
    return {k: v for k, v in vars(args).items() if not k.startswith("_") and k not in ("func",)}


def run_folder(args: argparse.Namespace, inputs=()):
    """The :class:`~troughscan.io.run_folder.RunFolder` of a subcommand writing ``args.out``, with its
    command line and options; refused at once when ``--out`` cannot take this run."""
    from ..io.run_folder import RunFolder

    return RunFolder(
        args.out,
        command=args.command,
        argv=getattr(args, "_argv", None),
        options=parsed_options(args),
        inputs=[p for p in inputs if p is not None],
        overwrite=getattr(args, "overwrite", False),
    )
