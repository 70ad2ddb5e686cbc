"""The scanner: a Faro Focus3D-class phase-shift terrestrial laser scanner and its error model.

The grid, the ranging noise and every other error term are configured here and evaluated in Rust
(``troughscan-core``: ``grid_cast`` and ``scanner``). Scanner frame: origin at the scanner centre,
z up along the vertical axis, azimuth from +x toward +y; row ``i`` looks at elevation
``90° − i·step`` (row 0 at the zenith, as in the full −62.5°…+90° field), column ``j`` at azimuth
``j·step``. Metres and radians unless a name says otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from .. import _core
from .._validate import finite, positive, transform_matrix
from ..errors import InputError
from ..geometry.parts import Part

#: The Focus3D's finest angular step: 360° / 40960 (degrees).
BASE_STEP_DEG = 360.0 / 40960.0
#: Supported resolutions 1/k.
RESOLUTIONS = (1, 2, 4, 5, 8, 10, 16, 20, 32)
#: Full vertical field of the Focus3D (degrees).
FULL_ELEVATION_RANGE = (-62.5, 90.0)


@dataclass(frozen=True)
class Specular:
    """Near-normal specular artifacts of a partially specular surface (paper Fig. 3).

    Within ``half_angle_deg`` of normal incidence the range error gains
    ``bias·(1 − θ/half_angle) + sigma·N(0, 1)``; such points are flagged ``SPECULAR``.
    """

    half_angle_deg: float = 2.0
    bias: float = 0.004
    sigma: float = 0.006


@dataclass(frozen=True)
class Material:
    """How a surface returns the beam.

    Attributes
    ----------
    reflectance : float
        Diffuse reflectance ρ at 905 nm (0..1]; 0 returns nothing (e.g. a mirror seen off-normal).
    noise_factor : float
        Multiplier on the datasheet ranging noise (1 for a diffuse target).
    specular : Specular or None
        Near-normal artifacts, for partially specular metal.
    """

    reflectance: float
    noise_factor: float = 1.0
    specular: Specular | None = None

    def __post_init__(self):
        if not (0.0 <= float(self.reflectance) <= 1.0):
            raise InputError("reflectance", f"must lie in [0, 1], got {self.reflectance!r}")
        positive(self.noise_factor, "noise_factor")

    @classmethod
    def diffuse(cls, reflectance: float) -> Material:
        return cls(reflectance)

    @classmethod
    def paper_metal(cls) -> Material:
        """The partially specular metal rear face of the paper.

        Its noise factor is calibrated so that overlapping scans of the paper campaign disagree
        with σ ≈ 3 mm, as in the paper's Table 3 ("a few times the nominal", §2.2).
        """
        return cls(reflectance=0.5, noise_factor=16.0, specular=Specular())

    def to_core(self) -> _core.ScanMaterial:
        """This material as the Rust kernel's typed value (angles in radians)."""
        sp = None
        if self.specular is not None:
            sp = _core.ScanSpecular(
                half_angle=math.radians(self.specular.half_angle_deg),
                bias=float(self.specular.bias),
                sigma=float(self.specular.sigma),
            )
        return _core.ScanMaterial(
            reflectance=float(self.reflectance), noise_factor=float(self.noise_factor), specular=sp
        )


def paper_materials() -> dict[Part, Material]:
    """The scene materials of the paper's campaign: metal shell and ribs, a concrete-like room.

    The mirror (reflective face) returns nothing: it is never seen from behind anyway.
    """
    metal = Material.paper_metal()
    return {
        Part.REFLECTIVE: Material(0.0),
        Part.REAR: metal,
        Part.RIB: metal,
        Part.FLOOR: Material.diffuse(0.4),
        Part.WALL: Material.diffuse(0.6),
    }


def datasheet_materials() -> dict[Part, Material]:
    """Every part a diffuse 90 %-reflectance target: the datasheet's best case."""
    m = Material.diffuse(0.9)
    return {p: (Material(0.0) if p == Part.REFLECTIVE else m) for p in Part}


@dataclass(frozen=True)
class ErrorModel:
    """Every error term of the simulated scanner, each switchable.

    Ranging noise (1σ, m): ``σ = a·(ρ cos θ / R²)^(−β) · noise_factor / √quality`` — a power law in
    the received signal fitted to the Focus3D datasheet (0.6 mm @ 10 m/90 %, 1.2 mm @ 10 m/10 %,
    0.95 mm @ 25 m/90 %, 2.2 mm @ 25 m/10 %, within 10 %); quality ``q`` averages ``q`` repeated
    measurements (the paper: quality 4 = 2× better SNR).

    Attributes
    ----------
    range_noise : bool
    noise_a : float
        a (m), 0.124 mm.
    noise_beta : float
        β, 0.325.
    range_offset_max : float
        Each scan draws a systematic range offset uniform in ±``range_offset_max`` (m); the
        datasheet bounds it by ±2 mm; the default 0.05 mm is consistent with the paper's residual
        means (−0.1…0 mm, Table 3).
    angular_sigma_deg : float
        1σ noise of each angle encoder (degrees); 0 disables.
    mixed_pixels : bool
        Beam footprint (3.0 mm exit, 0.19 mrad divergence) blending surfaces at depth edges.
    beam_exit_diameter, beam_divergence : float
        m and rad (full angle).
    beam_samples : int
        Sub-beams sampling the footprint at a depth edge.
    edge_threshold : float
        Range jump between neighbouring pixels that marks a depth edge (m).
    modulation_wavelength : float
        Phase-measurement wavelength (m) used to mix returns as phasors (assumed 2.4 m).
    specular : bool
        Near-normal artifacts on materials that define them.
    multipath : bool
        Multiple reflections at rib/shell corners: rear-face points within ``multipath_width`` of a
        rib plane come back ``U(0, multipath_max_excess)`` too far with probability
        ``multipath_probability·(1 − d/width)``.
    min_range, max_range : float
        Returns outside (m) are dropped (Focus3D: 0.6–120 m).
    max_incidence_deg : float
        Returns at grazing incidence beyond this are dropped.
    """

    range_noise: bool = True
    noise_a: float = 0.124e-3
    noise_beta: float = 0.325
    range_offset_max: float = 0.05e-3
    angular_sigma_deg: float = 0.002
    mixed_pixels: bool = True
    beam_exit_diameter: float = 3.0e-3
    beam_divergence: float = 0.19e-3
    beam_samples: int = 8
    edge_threshold: float = 0.02
    modulation_wavelength: float = 2.4
    specular: bool = True
    multipath: bool = True
    multipath_width: float = 0.05
    multipath_probability: float = 0.3
    multipath_max_excess: float = 0.020
    min_range: float = 0.6
    max_range: float = 120.0
    max_incidence_deg: float = 85.0

    def __post_init__(self):
        for name in (
            "noise_a",
            "noise_beta",
            "beam_exit_diameter",
            "beam_divergence",
            "edge_threshold",
            "modulation_wavelength",
            "multipath_width",
            "min_range",
            "max_range",
            "max_incidence_deg",
        ):
            positive(getattr(self, name), name)
        for name in ("range_offset_max", "angular_sigma_deg", "multipath_max_excess"):
            positive(getattr(self, name), name, allow_zero=True)
        if not 0 <= self.multipath_probability <= 1:
            raise InputError("multipath_probability", "must lie in [0, 1]")
        if self.min_range >= self.max_range:
            raise InputError("min_range", "must be below max_range")
        if int(self.beam_samples) < 1:
            raise InputError("beam_samples", "must be ≥ 1")

    @classmethod
    def ideal(cls) -> ErrorModel:
        """No error at all: points exactly on the surface (for testing geometry)."""
        return cls(
            range_noise=False,
            range_offset_max=0.0,
            angular_sigma_deg=0.0,
            mixed_pixels=False,
            specular=False,
            multipath=False,
        )

    def noise_sigma(
        self, reflectance: float, incidence_rad: float, range_m: float, quality: int = 1, noise_factor: float = 1.0
    ) -> float:
        """The ranging noise 1σ (m) of one return, as the Rust kernel computes it."""
        s = reflectance * max(math.cos(incidence_rad), 1e-3) / range_m**2
        return self.noise_a * s ** (-self.noise_beta) * noise_factor / math.sqrt(quality)

    def to_core(
        self, *, quality: int, range_offset: float, corner_z=(), structure_parts=(Part.REAR,)
    ) -> _core.ScannerErrorModel:
        """The error model of one scan as the Rust kernel's typed value: this model at ``quality``
        with the scan's systematic ``range_offset`` (m), multipath at the rib planes ``z = corner_z``
        on the ``structure_parts`` (angles in radians)."""
        beam = None
        if self.mixed_pixels:
            beam = _core.ScanBeam(
                exit_diameter=float(self.beam_exit_diameter),
                divergence=float(self.beam_divergence),
                samples=int(self.beam_samples),
                edge_threshold=float(self.edge_threshold),
                modulation_wavelength=float(self.modulation_wavelength),
            )
        mp = None
        if self.multipath and len(corner_z):
            mp = _core.ScanMultipath(
                planes=[([0.0, 0.0, 1.0], float(z)) for z in corner_z],
                width=float(self.multipath_width),
                probability=float(self.multipath_probability),
                max_excess=float(self.multipath_max_excess),
                part_mask=sum(1 << int(p) for p in structure_parts),
            )
        return _core.ScannerErrorModel(
            range_noise=bool(self.range_noise),
            noise_a=float(self.noise_a),
            noise_beta=float(self.noise_beta),
            quality=int(quality),
            range_offset=float(range_offset),
            angular_sigma=math.radians(self.angular_sigma_deg),
            beam=beam,
            specular=bool(self.specular),
            multipath=mp,
            min_range=float(self.min_range),
            max_range=float(self.max_range),
            max_incidence=math.radians(self.max_incidence_deg),
        )


@dataclass(frozen=True)
class Scanner:
    """A scanner profile: grid, quality, error model and scene materials.

    Use :meth:`focus3d_120s` for the paper's instrument.
    """

    name: str = "Faro Focus3D 120S"
    resolution: int = 8
    quality: int = 4
    elevation_range: tuple[float, float] | None = (-45.0, 45.0)
    errors: ErrorModel = field(default_factory=ErrorModel)
    materials: dict = field(default_factory=paper_materials)

    def __post_init__(self):
        if int(self.resolution) not in RESOLUTIONS:
            raise InputError("resolution", f"must be one of {RESOLUTIONS} (1/k), got {self.resolution!r}")
        if int(self.quality) < 1 or int(self.quality) > 64:
            raise InputError("quality", f"must be an integer in 1..64, got {self.quality!r}")
        if self.elevation_range is not None:
            lo, hi = (finite(v, "elevation_range") for v in self.elevation_range)
            if not (FULL_ELEVATION_RANGE[0] <= lo < hi <= FULL_ELEVATION_RANGE[1]):
                raise InputError(
                    "elevation_range", f"must satisfy -62.5 ≤ low < high ≤ 90 (degrees), got {self.elevation_range!r}"
                )
        missing = [p.name for p in Part if p not in self.materials]
        if missing:
            raise InputError("materials", f"no material for parts {missing}")

    @classmethod
    def focus3d_120s(
        cls,
        resolution: int = 8,
        quality: int = 4,
        elevation_range: tuple[float, float] | None = (-45.0, 45.0),
        errors: ErrorModel | None = None,
        materials: dict | None = None,
    ) -> Scanner:
        """The Faro Focus3D 120S with the paper's settings (1/8, quality 4, ±45° elevation).

        ``elevation_range=None`` gives the full −62.5°…+90° field.
        """
        return cls(
            resolution=resolution,
            quality=quality,
            elevation_range=None if elevation_range is None else tuple(elevation_range),
            errors=errors or ErrorModel(),
            materials=materials or paper_materials(),
        )

    def with_(self, **changes) -> Scanner:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    @property
    def step_deg(self) -> float:
        """Angular step between rows and between columns (degrees)."""
        return BASE_STEP_DEG * int(self.resolution)

    @property
    def full_grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the full −62.5°…+90° field (paper Table 2)."""
        span = FULL_ELEVATION_RANGE[1] - FULL_ELEVATION_RANGE[0]
        return int(math.ceil(span / self.step_deg - 1e-9)), 40960 // int(self.resolution)

    @property
    def row_range(self) -> tuple[int, int]:
        """First and one-past-last full-field row index inside the elevation range."""
        full_rows, _ = self.full_grid_shape
        if self.elevation_range is None:
            return 0, full_rows
        lo, hi = self.elevation_range
        top = FULL_ELEVATION_RANGE[1]
        first = int(math.ceil((top - hi) / self.step_deg - 1e-9))
        last = min(int(math.floor((top - lo) / self.step_deg + 1e-9)), full_rows - 1)
        return first, last + 1

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the configured grid."""
        r0, r1 = self.row_range
        return r1 - r0, self.full_grid_shape[1]

    @property
    def points_per_scan(self) -> int:
        rows, cols = self.grid_shape
        return rows * cols

    def point_spacing(self, range_m: float) -> float:
        """Spacing between neighbouring points at ``range_m`` (m), e.g. 12.27 mm at 10 m for 1/8."""
        return range_m * math.radians(self.step_deg)

    def core_grid(self) -> tuple[float, float, int, float, float, int]:
        """(el_top, del, nrows, az0, daz, ncols) in radians, for the Rust kernel."""
        step = math.radians(self.step_deg)
        r0, _ = self.row_range
        rows, cols = self.grid_shape
        return (math.radians(FULL_ELEVATION_RANGE[1]) - r0 * step, step, rows, 0.0, step, cols)

    def grid_for_core(self) -> _core.ScanGrid:
        """The grid of :meth:`core_grid` as the Rust kernel's typed value."""
        el_top, el_step, nrows, az0, az_step, ncols = self.core_grid()
        return _core.ScanGrid(el_top=el_top, el_step=el_step, nrows=nrows, az0=az0, az_step=az_step, ncols=ncols)

    def materials_for_core(self) -> list[_core.ScanMaterial]:
        """Materials as a list indexed by part label."""
        return [self.materials[p].to_core() for p in sorted(Part, key=int)]

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "resolution": int(self.resolution),
            "quality": int(self.quality),
            "elevation_range_deg": None if self.elevation_range is None else list(self.elevation_range),
            "grid_shape": list(self.grid_shape),
            "step_deg": self.step_deg,
            "errors": dataclasses.asdict(self.errors),
            "materials": {p.name.lower(): dataclasses.asdict(m) for p, m in self.materials.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> Scanner:
        mats = {}
        for name, m in d.get("materials", {}).items():
            sp = m.get("specular")
            mats[Part[name.upper()]] = Material(
                m["reflectance"], m.get("noise_factor", 1.0), Specular(**sp) if sp else None
            )
        er = d.get("elevation_range_deg")
        return cls(
            name=d.get("name", "Faro Focus3D 120S"),
            resolution=d.get("resolution", 8),
            quality=d.get("quality", 4),
            elevation_range=None if er is None else tuple(er),
            errors=ErrorModel(**d.get("errors", {})),
            materials=mats or paper_materials(),
        )


def cast_scan(index, T_world_scan, scanner: Scanner):
    """Ray-cast the whole grid of ``scanner`` at pose ``T_world_scan`` against ``index``.

    Returns
    -------
    t : (rows, cols) float64
        Range to the nearest hit (m), ``inf`` on a miss.
    triangle : (rows, cols) int64
        Triangle hit, ``-1`` on a miss.
    """
    T = transform_matrix(T_world_scan, "T_world_scan")
    return index.cast_grid(T[:3, 3], T[:3, :3], scanner.core_grid())
