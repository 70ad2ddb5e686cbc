"""``troughscan optics``: the intercept factor of a measured surface by Monte-Carlo ray trace (γ,
its uncertainty, the design's γ and the loss, flux on the receiver, FDx map, acceptance)."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

from ..optics.sun import SUNSHAPES
from ._options import Length, add_length, add_out, add_overwrite, add_quiet, add_seed, count, run_folder

__all__ = ["add_optics_options", "add_parser", "load_surface", "optical_setup", "run"]

#: The plausible ranges of a receiver tube's outer diameter and length.
RECEIVER_DIAMETER = Length("receiver diameter", 0.005, 0.5)
RECEIVER_LENGTH = Length("receiver length", 0.1, 500.0)

_ANGLE = re.compile(r"^\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)\s*(mrad|rad|deg|°)?\s*$")
_TO_RAD = {"mrad": 1e-3, "rad": 1.0, "deg": math.pi / 180, "°": math.pi / 180}


def angle(default_unit: str, limit_rad: float, *, signed: bool = True):
    """An argparse ``type``: an angle with an optional unit (mrad, rad, deg), bare numbers in
    ``default_unit``; returns radians, refused beyond ``limit_rad``."""

    def parse(text) -> float:
        m = _ANGLE.match(str(text))
        if not m:
            raise argparse.ArgumentTypeError(f"expected an angle such as 2mrad or 0.5deg, got {text!r}")
        value = float(m.group(1)) * _TO_RAD[m.group(2) or default_unit]
        if not math.isfinite(value) or abs(value) >= limit_rad or (value < 0 and not signed):
            raise argparse.ArgumentTypeError(f"{text!r} is outside {'±' if signed else '0…'}{limit_rad:g} rad")
        return value

    parse.__name__ = "angle"
    return parse


def ray_count(text) -> int:
    """An argparse ``type``: a number of rays ≥ 1, e.g. ``1000000`` or ``1e7``."""
    try:
        value = float(str(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of rays such as 1e6, got {text!r}") from None
    if not (math.isfinite(value) and value == int(value) and 1 <= value <= 1e11):
        raise argparse.ArgumentTypeError(f"expected a whole number of rays from 1 to 1e11, got {text!r}")
    return int(value)


def add_optics_options(p: argparse.ArgumentParser, *, rays: int = 1_000_000) -> None:
    """The options of an optical system, shared by ``troughscan optics`` and ``troughscan export``:
    ``--receiver-diameter``, ``--receiver-length``, ``--sun`` with ``--half-angle``/``--sigma``/``--csr``,
    ``--slope-error``, ``--specularity-error``, ``--reflectivity``, ``--tracking-error``,
    ``--incidence``, ``--rays`` and ``--seed``; :func:`optical_setup` builds them."""
    add_length(p, "--receiver-diameter", RECEIVER_DIAMETER, 0.07, "outer diameter of the receiver tube")
    add_length(
        p, "--receiver-length", RECEIVER_LENGTH, None, "length of the tube, centred at z = 0 (default: the mirror's)"
    )
    p.add_argument("--sun", choices=SUNSHAPES, default="pillbox", help="sunshape")
    p.add_argument(
        "--half-angle",
        type=angle("mrad", 0.1, signed=False),
        default=4.65e-3,
        metavar="ANGLE",
        help="pillbox half-angle, bare numbers in mrad (default: 4.65 mrad)",
    )
    p.add_argument(
        "--sigma",
        type=angle("mrad", 0.05, signed=False),
        default=2.325e-3,
        metavar="ANGLE",
        help="gaussian sunshape σ per axis, bare numbers in mrad (default: 2.325 mrad)",
    )
    p.add_argument("--csr", type=float, default=0.1, metavar="CSR", help="Buie circumsolar ratio χ, 0 < CSR < 1")
    p.add_argument(
        "--slope-error",
        type=angle("mrad", 0.05, signed=False),
        default=0.0,
        metavar="ANGLE",
        help="residual slope error σ per axis on the normal, below the surface's resolution; bare numbers in "
        "mrad (default: 0)",
    )
    p.add_argument(
        "--specularity-error",
        type=angle("mrad", 0.05, signed=False),
        default=0.0,
        metavar="ANGLE",
        help="specularity error σ per axis on the reflected ray, bare numbers in mrad (default: 0)",
    )
    p.add_argument("--reflectivity", type=float, default=1.0, metavar="R", help="mirror reflectivity, 0…1")
    p.add_argument(
        "--tracking-error",
        type=angle("mrad", 0.2),
        default=0.0,
        metavar="ANGLE",
        help="tracking error about the collector axis, bare numbers in mrad (default: 0)",
    )
    p.add_argument(
        "--incidence",
        type=angle("deg", math.radians(80)),
        default=0.0,
        metavar="ANGLE",
        help="incidence angle along the collector, bare numbers in degrees (default: 0)",
    )
    p.add_argument("--rays", type=ray_count, default=rays, metavar="N", help="rays to trace, e.g. 1e7")
    add_seed(p, help="ray seed, an integer ≥ 0")


def optical_setup(args: argparse.Namespace):
    """The :class:`troughscan.optics.OpticalSetup` of the options :func:`add_optics_options` added."""
    from ..optics import MirrorOptics, OpticalSetup, Receiver, Sun

    parameter = {"pillbox": args.half_angle, "gaussian": args.sigma, "buie": args.csr}[args.sun]
    length = None if args.receiver_length is None else (-args.receiver_length / 2, args.receiver_length / 2)
    return OpticalSetup(
        sun=Sun(args.sun, parameter),
        receiver=Receiver(diameter=args.receiver_diameter, length=length),
        mirror=MirrorOptics(args.reflectivity, args.slope_error, args.specularity_error),
        incidence=args.incidence,
        tracking_error=args.tracking_error,
        rays=args.rays,
        seed=args.seed,
    )


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan optics SURFACE --out DIR …`` to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "optics",
        help="intercept factor of a surface by ray trace: γ, loss against the design, flux, FDx, acceptance",
        description="Trace sun rays over a reflective surface (collector frame) to the receiver tube on the "
        "design focal line and write DIR/optics.json (intercept_factor, its Monte-Carlo error and measurement "
        "sigma, the design's, per strip, acceptance), PNG figures, the traced surface for SolTrace and Tonatiuh++ "
        "and DIR/manifest.json. SURFACE is a "
        "DeviationGrid .npz, or a surface model (its .npz or the `troughscan surface` folder holding it).",
    )
    p.add_argument("surface", metavar="SURFACE", help="DeviationGrid .npz, surface model .npz or folder")
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    add_optics_options(p)
    p.add_argument(
        "--samples", type=count(0), default=None, metavar="K", help="posterior samples of a surface model (default 16)"
    )
    p.add_argument("--no-curves", action="store_true", help="skip the acceptance and slope-error curves")
    p.add_argument(
        "--no-exports",
        action="store_true",
        help="do not write the surface for SolTrace (.stinput + .csi) and Tonatiuh++ (.tnhpp + .obj) beside "
        "the results",
    )
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def load_surface(path):
    """A DeviationGrid from its .npz, or a surface model from its .npz or the folder holding
    ``surface_model.npz``."""
    from ..errors import FileFormatError
    from ..surface.grid import DeviationGrid

    path = Path(path)
    if path.is_dir():
        path = path / "surface_model.npz"
    if not path.is_file():
        raise FileFormatError(path, "no such surface file")
    try:
        return DeviationGrid.load(path)
    except FileFormatError as grid_error:
        from .. import surface as surface_pkg

        model = getattr(surface_pkg, "SurfaceModel", None)
        if model is None or not hasattr(model, "load"):
            raise grid_error from None
        return model.load(path)


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan optics``; returns 0."""
    from ..optics import intercept_factor, write_outputs
    from ..progress import progress_bar

    setup = optical_setup(args)
    with (
        run_folder(args, inputs=[args.surface]) as folder,
        progress_bar(1, "ray tracing", not args.quiet, unit="trace") as bar,
    ):
        surface = load_surface(args.surface)
        result = intercept_factor(
            surface,
            sun=setup.sun,
            rays=setup.rays,
            seed=setup.seed,
            slope_error=setup.mirror.slope_error,
            specularity_error=setup.mirror.specularity_error,
            reflectivity=setup.mirror.reflectivity,
            tracking_error=setup.tracking_error,
            incidence=setup.incidence,
            receiver=setup.receiver,
            samples=args.samples,
            curves=not args.no_curves,
            progress=bar,
        )
        paths = write_outputs(folder, result, name=Path(args.surface).stem, setup=None if args.no_exports else setup)
    if not args.quiet:
        sigma = "" if result.gamma_sigma is None else f", measurement σ {result.gamma_sigma:.4f}"
        print(
            f"intercept factor γ = {result.gamma:.4f} ± {result.gamma_se:.4f} (Monte Carlo){sigma}; "
            f"design {result.gamma_design:.4f}, loss Δγ = {result.loss:+.4f}; {result.tally.on_mirror} rays "
            f"at {result.rays_per_second:.3g} rays/s ({setup.sun.describe()})"
        )
        for a in result.acceptance:
            print(f"acceptance at {round(100 * a.level)} % of peak: ±{1e3 * a.half_width:.2f} mrad")
        print("wrote " + ", ".join(str(folder.final / p.name) for p in paths.values()))
    return 0
