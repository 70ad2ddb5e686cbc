"""Export a measured trough to NREL SolTrace: a complete ``.stinput`` system (sun, mirror, receiver
tube, optics, trace settings) with the mirror as one element per strip along the collector, each a
cubic-spline profile (``.csi``) across the aperture — SolTrace's most trough-native way to read a
measured shape — so that users continue in the tool they know and SolTrace traces the measured
surface as it is (issue 14, item 4).

The surface is a :class:`~troughscan.surface.DeviationGrid` (design, planted truth, the fitted
model's mean or one posterior sample): its smooth interpolant is sampled, never raw points, whose
noise would become slope noise. The rest of the system is the optics stage's optical setup (sun,
receiver, mirror optics, sun direction, rays, seed; checked by ``_export_common.check_setup``).

Format conventions this module relies on (from SolTrace's own reader and tracer, coretrace and
``strace/main.cpp`` of github.com/NREL/SolTrace, and its GUI's ``project.cpp``):

- **File layout.** ``# SOLTRACE VERSION 3.4.0 INPUT FILE``; ``SUN`` / ``XYZ`` / ``USER SHAPE
  DATA`` lines; ``OPTICS LIST COUNT`` and per optic an ``OPTICAL PAIR name`` line with a front and a
  back ``OPTICAL.v2`` line (tab-separated: distribution, aperture-stop/grating type, surface number,
  diffraction order, reflectivity, transmissivity, RMS slope error (mrad), RMS specularity error
  (mrad), refractive index real/imaginary, 4 grating coefficients, reflectivity-table flag and
  count, transmissivity-table flag and count); ``STAGE LIST COUNT``; per stage a ``STAGE XYZ … AIM …
  ZROT … VIRTUAL … MULTIHIT … ELEMENTS n TRACETHROUGH …`` line, its name, and one 30-field line per
  element (enabled; origin x y z; aim point x y z; z-rotation (degrees); aperture code and 8
  parameters; surface code and 8 parameters; surface file; optic name; interaction 2 = reflection;
  comment); a final ``TRACE`` line (ray count, maximum sun rays, CPUs, seed, sunshape and optical
  errors on) that the GUI (≥ 3.4) reads and ``strace`` ignores — ``strace`` takes those settings on
  its command line.
- **Units.** Lengths in metres (SolTrace is unit-agnostic; every length here is m); sun half-width,
  σ, slope and specularity errors and the user sunshape's angles in **mrad**; z-rotation in degrees.
- **Frames.** SolTrace's global frame is the collector frame permuted, ``(X, Y, Z) = (y, z, x)``
  (a proper rotation: X across the aperture, Y along the collector, Z the optical axis toward the
  focus), so SolTrace's "up" is the trough's optical axis and its single-axis-curvature elements
  (curved in x, straight along y) are the trough's strips. An element's local frame has its origin
  at the element's ``XYZ`` and its z axis toward the aim point; with the aim straight along +Z and
  z-rotation 0 the local axes are the global ones (SolTrace's Euler angles atan2(dx, dz), asin(dy),
  zrot are all zero). Every mirror strip is placed so: origin ``(0, z_c, 0)`` (the design vertex
  line at the strip's centre ``z_c``), aim ``(0, z_c, 1)``; its local ``(x, y, z)`` is the
  collector's ``(y, z − z_c, x)``.
- **Mirror strips.** Surface ``i`` with a ``.csi`` file: first line the number of knots N, then N
  lines ``x z`` (local, m: the surface's aperture coordinate and its height along the optical axis),
  then one line ``dz/dx`` at the first and at the last knot; SolTrace builds the cubic spline
  through the knots with those end slopes (clamped; Numerical Recipes' ``spline``/``splint``) and
  evaluates z and dz/dx with it, independent of local y. Aperture ``l`` (single-axis curvature
  section) with parameters ``x1 = x[0]``, ``x2 = x[N−1]`` (SolTrace refuses an aperture wider
  than the knots; both are written with the same digits) and ``L`` = the strip's length along
  local y. The knots are the surface points ``S(y_k, z_c)`` of the grid's interpolant at its
  y nodes subdivided ``knots_per_cell`` times, so x is the surface point's own y (not the design
  foot point) and z its x; the end slopes are the profile's exact tangents there. The profile at
  ``z_c`` stands for the whole strip: the axial slope ∂d/∂z is dropped (it tilts a reflected ray
  along the receiver, which costs γ only at second order, and at the receiver's ends), so strips
  should be short where the surface varies along z. Files are referenced by bare name: the GUI
  looks for them beside the ``.stinput``, ``strace`` in its working directory (run it there).
- **Receiver.** Surface ``t`` (cylinder: axis along local y through local ``(0, 0, 1/c)``, c the
  first surface parameter = 1/radius) with aperture ``l`` ``x1 = x2 = 0`` (the whole tube) and
  ``L`` = the tube's length. Its origin is at the tube's top ``(y_r, z_mid, x_r + R)`` and it aims
  straight down, so the axis lies at ``(x_r, y_r)`` of the collector frame (as SolTrace's own LS-3
  sample places its tube). Optic: reflectivity and transmissivity 0 on both faces (a perfect
  absorber).
- **Stages.** Stage 1 the mirror strips, stage 2 the receiver, both at the global origin aimed +Z.
  SolTrace traces stage by stage, so the tube does not shade the mirror (a receiver with a
  ``shading_diameter`` is refused rather than exported as something else). The mirror stage is not
  multi-hit: a ray reflected by a trough's concave profile cannot meet the mirror again (it rises
  past the focal line), and a second pass would only risk re-finding the point it left.
- **Sun.** ``SUN PTSRC 0 SHAPE p|g|d SIGMA σ HALFWIDTH h`` (mrad; SolTrace uses SIGMA for ``g``,
  HALFWIDTH for ``p``); ``XYZ`` is a point along the direction toward the sun (SolTrace
  normalises it): 100 × the sun direction in SolTrace's frame; the Buie sun as a user table
  (``d``) of relative radiance against angle (mrad), which SolTrace samples by rejection on the
  square of half-side the last angle, linearly interpolated.
- **Optics.** Every property is written explicitly, never left to a default (pysoltrace's are
  reflectivity 0.96, slope error 0.95 mrad, specularity 0.2 mrad; the GUI's others):
  mirror front reflectivity, transmissivity 0, slope error and specularity error with
  distribution ``g`` (σ per axis; slope error on the normal, specularity on the reflected ray);
  mirror back reflectivity 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validate import positive
from ..errors import InputError
from ..optics.sun import buie_table
from ._atomic import write_text_atomic
from ._export_common import check_setup, receiver_line, sun_direction

__all__ = ["SolTraceExport", "strip_profile", "write_soltrace"]

#: Version written in the header: the GUI reads the trailing TRACE line from 3.4 on.
SOLTRACE_FILE_VERSION = "3.4.0"
MIRROR_OPTIC = "troughscan mirror"
ABSORBER_OPTIC = "troughscan absorber"


@dataclass(frozen=True)
class SolTraceExport:
    """What :func:`write_soltrace` wrote.

    Attributes
    ----------
    stinput : Path
        The system file.
    surface_files : tuple of Path
        One ``.csi`` per strip, beside it.
    strip_z : (n,) float64
        Centre z of each strip (m, collector frame); its profile is the surface's there.
    strip_length : float
        Length of every strip along z (m).
    knots : int
        Knots per strip profile.
    """

    stinput: Path
    surface_files: tuple[Path, ...]
    strip_z: np.ndarray
    strip_length: float
    knots: int


def _num(v: float) -> str:
    """A length or angle as written (15 significant digits: a round trip within 1e-15 relative,
    and the same digits wherever a value must compare equal in SolTrace)."""
    return format(float(v), ".15g")


def _grid(grid):
    from ..surface.grid import DeviationGrid

    if not isinstance(grid, DeviationGrid):
        raise InputError("grid", f"expected a DeviationGrid, got {type(grid).__name__}")
    return grid


def strip_profile(grid, z: float, *, knots_per_cell: int = 4) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The surface's profile across the aperture at ``z`` as SolTrace's ``.csi`` knots.

    Returns ``(x, h, slope_first, slope_last)``: knot abscissae ``x`` = the surface points' y and
    heights ``h`` = their x (m, collector frame; SolTrace's local x and z), at the grid's y nodes
    subdivided ``knots_per_cell`` times, and the profile's slope ``dh/dx`` at the first and last knot.
    """
    grid = _grid(grid)
    if isinstance(knots_per_cell, bool) or not isinstance(knots_per_cell, (int, np.integer)) or knots_per_cell < 1:
        raise InputError("knots_per_cell", f"expected an integer ≥ 1, got {knots_per_cell!r}")
    y = np.linspace(grid.y[0], grid.y[-1], (grid.y.size - 1) * int(knots_per_cell) + 1)
    S, N = grid.surface_at(y, np.full_like(y, float(z)))
    x, h = S[:, 1], S[:, 0]
    if not (np.diff(x) > 0).all():
        raise InputError("grid", f"the profile at z = {z} m folds over (its y is not increasing): not a height field")
    # The profile S(y, z) lies in the plane z = const (the design normal has no z part), so its
    # slope is the tangent's ratio: with N ∝ (S_y,y, −S_y,x, ·), dh/dx = −N_y/N_x.
    slope = -N[:, 1] / N[:, 0]
    return x, h, float(slope[0]), float(slope[-1])


def _csi_text(x: np.ndarray, h: np.ndarray, s0: float, s1: float) -> str:
    lines = [str(x.size)]
    lines += [f"{_num(a)}\t{_num(b)}" for a, b in zip(x, h, strict=True)]
    lines.append(f"{_num(s0)}\t{_num(s1)}")
    return "\n".join(lines) + "\n"


def _to_soltrace(v) -> tuple[float, float, float]:
    """A collector-frame point or vector in SolTrace's global frame ``(X, Y, Z) = (y, z, x)``."""
    return float(v[1]), float(v[2]), float(v[0])


def _optic(name: str, front: tuple[float, float, float], back: tuple[float, float, float]) -> list[str]:
    """``OPTICAL PAIR`` with front and back (reflectivity, slope error mrad, specularity mrad)."""
    out = [f"OPTICAL PAIR\t{name}"]
    for refl, slope, spec in (front, back):
        fields = ["OPTICAL.v2", "g", "3", "1", "4", _num(refl), "0", _num(slope), _num(spec), "1", "0"]
        fields += ["0"] * 4 + ["0", "0", "0", "0"]
        out.append("\t".join(fields))
    return out


def _element(origin, aim, aperture, ap_params, surface, surf_params, surface_file, optic, comment) -> str:
    fields = ["1", *map(_num, origin), *map(_num, aim), "0", aperture]
    fields += [p if isinstance(p, str) else _num(p) for p in list(ap_params) + [0.0] * (8 - len(ap_params))]
    fields += [surface] + [_num(p) for p in list(surf_params) + [0.0] * (8 - len(surf_params))]
    fields += [surface_file, optic, "2", comment]
    assert len(fields) == 30
    return "\t".join(fields)


def _stage(name: str, elements: list[str], *, multihit: bool) -> list[str]:
    head = (
        f"STAGE\tXYZ\t0\t0\t0\tAIM\t0\t0\t1\tZROT\t0\tVIRTUAL\t0\tMULTIHIT\t{int(multihit)}"
        f"\tELEMENTS\t{len(elements)}\tTRACETHROUGH\t0"
    )
    return [head, name, *elements]


def _sun_lines(setup) -> list[str]:
    shape = {"pillbox": "p", "gaussian": "g", "buie": "d"}[setup.sun.shape]
    # SolTrace reads SIGMA for a Gaussian sun, HALFWIDTH for a pillbox; both are written.
    sigma = half = setup.sun.parameter * 1e3 if setup.sun.shape != "buie" else 0.0
    X, Y, Z = (100.0 * c for c in _to_soltrace(sun_direction(setup)))
    lines = [
        f"SUN\tPTSRC\t0\tSHAPE\t{shape}\tSIGMA\t{_num(sigma)}\tHALFWIDTH\t{_num(half)}",
        f"XYZ\t{_num(X)}\t{_num(Y)}\t{_num(Z)}\tUSELDH\t0\tLDH\t0\t0\t0",
    ]
    if setup.sun.shape != "buie":
        lines.append("USER SHAPE DATA\t0")
    else:
        theta, radiance = buie_table(setup.sun.parameter)
        lines.append(f"USER SHAPE DATA\t{theta.size}")
        lines += [f"{_num(t * 1e3)}\t{_num(r)}" for t, r in zip(theta, radiance, strict=True)]
    return lines


def write_soltrace(
    path,
    grid,
    setup,
    *,
    strip_width: float = 0.25,
    knots_per_cell: int = 4,
    inputs=(),
) -> SolTraceExport:
    """Write ``grid`` with ``setup`` as a SolTrace system: ``path`` (``.stinput``) and one
    ``<stem>_stripNNN.csi`` per strip beside it (conventions in the module docstring).

    Parameters
    ----------
    path : path-like
        The ``.stinput`` to write (atomically; the ``.csi`` files first, so a complete ``.stinput``
        always has its profiles). Never written over one of ``inputs``.
    grid : DeviationGrid
        The reflective surface (collector frame).
    setup : optical setup
        The optics stage's ``OpticalSetup`` (sun, receiver with its axis along z and no shading,
        mirror optics, incidence, tracking error, rays, seed).
    strip_width : float
        Largest strip length along z (m); the grid's z extent is cut into equal strips.
    knots_per_cell : int
        Spline knots per grid cell across the aperture (the knots sample the grid's interpolant;
        SolTrace's C² spline spreads the C¹ interpolant's second-derivative jumps J at the grid
        nodes over a knot spacing h, slope error ≈ 0.14 J h: 4 knots per 5 cm cell keep a 6 mm
        dent within 0.01 mrad).
    inputs : iterable of path-like
        Files the caller read, never overwritten.
    """
    grid = _grid(grid)
    setup = check_setup(setup)
    if setup.receiver.shading_diameter is not None:
        raise InputError(
            "receiver",
            "SolTrace's two-stage trough does not shade the mirror: export without shading_diameter "
            "(troughscan traces the same system with shading off)",
        )
    path = Path(path)
    if path.suffix.lower() != ".stinput":
        raise InputError("path", f"a SolTrace system file ends in .stinput, got {path.name!r}")
    if path.is_dir():
        raise InputError("path", f"{path} is a directory")
    width = positive(strip_width, "strip_width")
    z0, z1 = float(grid.z[0]), float(grid.z[-1])
    n_strips = max(1, math.ceil((z1 - z0) / width - 1e-9))
    length = (z1 - z0) / n_strips
    strip_z = z0 + (np.arange(n_strips) + 0.5) * length
    digits = max(3, len(str(n_strips - 1)))
    inputs = tuple(inputs)

    profiles = [strip_profile(grid, zc, knots_per_cell=knots_per_cell) for zc in strip_z]
    files, strips = [], []
    for k, (zc, (x, h, s0, s1)) in enumerate(zip(strip_z, profiles, strict=True)):
        csi = path.with_name(f"{path.stem}_strip{k:0{digits}d}.csi")
        files.append((csi, _csi_text(x, h, s0, s1)))
        x1, x2 = _num(x[0]), _num(x[-1])
        strips.append(
            _element(
                (0.0, zc, 0.0),
                (0.0, zc, 1.0),
                "l",
                [x1, x2, length],
                "i",
                [],
                csi.name,
                MIRROR_OPTIC,
                f"strip {k}: z {zc - length / 2:.4f} to {zc + length / 2:.4f} m, profile at z {zc:.4f} m",
            )
        )

    tube = receiver_line(setup, grid)
    top = _to_soltrace((tube.x + tube.radius, tube.y, tube.z_mid))
    below = _to_soltrace((tube.x + tube.radius - 1.0, tube.y, tube.z_mid))
    receiver = _element(
        top,
        below,
        "l",
        [0.0, 0.0, tube.length],
        "t",
        [1.0 / tube.radius],
        "",
        ABSORBER_OPTIC,
        f"receiver tube: {2e3 * tube.radius:.1f} mm, axis at x {tube.x:.4f} y {tube.y:.4f} m, "
        f"z {tube.z_min:.4f} to {tube.z_max:.4f} m",
    )

    slope, spec = setup.mirror.slope_error * 1e3, setup.mirror.specularity_error * 1e3
    nsun = min(2**31 - 1, 100 * setup.rays)
    lines = [f"# SOLTRACE VERSION {SOLTRACE_FILE_VERSION} INPUT FILE"]
    lines += _sun_lines(setup)
    lines.append("OPTICS LIST COUNT\t2")
    lines += _optic(MIRROR_OPTIC, (setup.mirror.reflectivity, slope, spec), (0.0, slope, spec))
    lines += _optic(ABSORBER_OPTIC, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    lines.append("STAGE LIST COUNT\t2")
    lines += _stage(f"troughscan mirror: {grid.label or 'surface'}", strips, multihit=False)
    lines += _stage("troughscan receiver", [receiver], multihit=False)
    lines.append(
        f"TRACE\tNRAY\t{setup.rays}\tNSUN\t{nsun}\tCPU\t1\tSEED\t{setup.seed}\tSUNSHAPE\t1\tERRORS\t1\tPTFOCUS\t0"
    )

    for csi, text in files:
        write_text_atomic(csi, text, inputs=inputs)
    write_text_atomic(path, "\n".join(lines) + "\n", inputs=inputs)
    return SolTraceExport(
        stinput=path,
        surface_files=tuple(p for p, _ in files),
        strip_z=strip_z,
        strip_length=length,
        knots=profiles[0][0].size,
    )
