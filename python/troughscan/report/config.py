"""The study configuration: one TOML file describing collector, scanner, stations, load cases,
as-built deviations and analysis parameters, so a run is reproducible and can be re-run from the
parameters its report records (``troughscan demo --config FILE``).

Every section is optional; what is missing takes the paper's defaults (the shared ones, such as the
focal length 1.710 m and the inspection gate 0.20 m, from :mod:`troughscan.defaults`). Units:
metres, degrees where the key says ``_deg``.

.. code-block:: toml

    seed = 0
    load_cases = ["gravity", "torsion"]

    [collector]            # Collector fields (focal_length, length, aperture, rib_z, ...)
    focal_length = 1.710

    [scanner]              # Scanner.focus3d_120s arguments
    resolution = 8
    quality = 4
    elevation_range_deg = [-45.0, 45.0]

    [stations]             # Campaign.paper arguments
    distance_behind = 5.0
    pose_error = { translation = 0.03, heading_deg = 1.0, tilt_deg = 0.1 }

    [as_built]             # AsBuilt (demo only)
    torsion_stiffness_ratio = 0.96

    [registration]         # register_scans keyword arguments
    [inspection]           # inspect keyword arguments (gate = 0.20, ...)
    [focus]                # strip_focus keyword arguments (z = [...], width = 0.05, ...)
    [surface]              # fit_surface keyword arguments (cell = 0.03, min_lengthscale = 0.3, ...)
    [optics]               # intercept_factor keyword arguments (rays, samples, receiver_diameter = 0.07, ...)

    [tolerances]           # the report's verdict (Tolerances; millimetres)
    rms_deviation_mm = 5.0 # RMS deviation from the reference, overall and per strip
    abs_delta_x_mm = 10.0  # |Δx| of the focus, per strip and the worst strip
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomllib

from ..errors import FileFormatError, InputError

_SECTIONS = (
    "collector",
    "scanner",
    "stations",
    "as_built",
    "registration",
    "inspection",
    "focus",
    "surface",
    "optics",
    "tolerances",
)
_TOP = ("seed", "load_cases", "quick") + _SECTIONS


@dataclass
class StudyConfig:
    """Parsed study configuration (plain data; see the module docstring for the schema)."""

    seed: int = 0
    load_cases: tuple = ("gravity", "torsion")
    quick: bool = False
    collector: dict = field(default_factory=dict)
    scanner: dict = field(default_factory=dict)
    stations: dict = field(default_factory=dict)
    as_built: dict = field(default_factory=dict)
    registration: dict = field(default_factory=dict)
    inspection: dict = field(default_factory=dict)
    focus: dict = field(default_factory=dict)
    surface: dict = field(default_factory=dict)
    optics: dict = field(default_factory=dict)
    tolerances: dict = field(default_factory=dict)

    def __post_init__(self):
        from ..scanner.simulate import LOAD_CASES

        for lc in self.load_cases:
            if lc not in LOAD_CASES:
                raise InputError("load_cases", f"unknown load case {lc!r}; expected some of {LOAD_CASES}")
        for name in _SECTIONS:
            if not isinstance(getattr(self, name), dict):
                raise InputError(name, "must be a table")
        self.load_cases = tuple(self.load_cases)
        Tolerances.from_dict(self.tolerances)  # checked here: a typo fails when the file is read

    @classmethod
    def from_dict(cls, d: dict) -> StudyConfig:
        unknown = sorted(set(d) - set(_TOP))
        if unknown:
            raise InputError("config", f"unknown keys {unknown}; expected some of {list(_TOP)}")
        return cls(**d)

    @classmethod
    def load(cls, path) -> StudyConfig:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise FileFormatError(path, "config file does not exist") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(path, f"not valid TOML ({exc})") from None
        try:
            return cls.from_dict(data)
        except InputError as exc:
            raise FileFormatError(path, str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": int(self.seed),
            "load_cases": list(self.load_cases),
            "quick": bool(self.quick),
            **{name: dict(getattr(self, name)) for name in _SECTIONS},
        }

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(_drop_none(self.to_dict()))

    def save(self, path) -> None:
        from ..io._atomic import write_text_atomic

        write_text_atomic(path, self.to_toml())


def _drop_none(d):
    """TOML has no null: drop None values (they mean "default")."""
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, (list, tuple)):
        return [_drop_none(v) for v in d]
    return d


@dataclass(frozen=True)
class Tolerances:
    """What a measured collector must meet for the report's verdict (millimetres).

    Parameters
    ----------
    rms_deviation_mm : float
        Largest RMS of the signed deviations from the reference (best-fit, Table 5/7), over the
        whole cloud and over each focus strip's points. Default 5 mm (above the paper's 4.6 mm).
    abs_delta_x_mm : float
        Largest |Δx| of the focus from the design focal length (Table 6), per strip. Default 10 mm.
    """

    rms_deviation_mm: float = 5.0
    abs_delta_x_mm: float = 10.0

    def __post_init__(self):
        from .._validate import positive

        for name in ("rms_deviation_mm", "abs_delta_x_mm"):
            object.__setattr__(self, name, positive(getattr(self, name), name))

    @classmethod
    def from_dict(cls, d: dict) -> Tolerances:
        """From the ``[tolerances]`` table (missing keys take the defaults); unknown keys are an
        :class:`~troughscan.errors.InputError`."""
        names = ("rms_deviation_mm", "abs_delta_x_mm")
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise InputError("tolerances", f"unknown keys {unknown}; expected some of {list(names)}")
        return cls(**d)

    @classmethod
    def from_config(cls, config: StudyConfig | None) -> Tolerances:
        """The tolerances of a study configuration (the defaults when ``config`` is None)."""
        return cls() if config is None else cls.from_dict(config.tolerances)

    def to_dict(self) -> dict[str, float]:
        return {"rms_deviation_mm": self.rms_deviation_mm, "abs_delta_x_mm": self.abs_delta_x_mm}
