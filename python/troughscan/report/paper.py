"""The reference study's published numbers (Guidi et al., Energies 2020, 13, 5607), for
side-by-side comparison in reports and for tests. Millimetres unless a name says otherwise."""

from __future__ import annotations

from ..defaults import FOCAL_LENGTH_M, MEASUREMENT_SIGMA_MM

#: Table 3: residual alignment error of each scan vs scan 2 (1-based scan → (mean_mm, sigma_mm)).
TABLE_3 = {
    1: (-0.029, 2.98),
    3: (-0.034, 2.97),
    4: (-0.027, 3.02),
    5: (-0.015, 3.08),
    6: (-0.025, 3.17),
    7: (-0.037, 3.01),
    8: (-0.047, 2.90),
    9: (-0.025, 3.02),
    10: (-0.002, 2.95),
    11: (-0.099, 3.01),
    12: (-0.011, 2.95),
}

#: Table 5 (gravity) and Table 7 (gravity + torsion): best-fit of the cloud to the FE model.
TABLE_5 = {
    "points_analyzed": 8_888_962,
    "mean_mm": 0.197,
    "sigma_mm": 4.615,
    "rms_mm": 4.619,
    "max_mm": 20.00,
    "min_mm": -20.00,
    "iterations": 59,
}
TABLE_7 = {
    "points_analyzed": 4_225_561,
    "mean_mm": 0.413,
    "sigma_mm": 4.203,
    "rms_mm": 4.225,
    "max_mm": 20.00,
    "min_mm": -20.00,
    "iterations": 26,
}

#: The inspection table of each load case: (its name in the paper, the table).
INSPECTION_TABLES = {"gravity": ("Table 5", TABLE_5), "torsion": ("Table 7", TABLE_7)}

#: Table 6: strip z (m) → (focus x, focus y, focus-to-trough distance, focus Δx), mm.
TABLE_6 = {
    5.8: (1720.35, -0.24, 1718.56, 8.56),
    5.0: (1718.28, -0.20, 1716.49, 6.49),
    3.0: (1719.39, -0.09, 1717.59, 7.59),
    1.0: (1720.60, -0.11, 1718.81, 8.81),
    -1.0: (1720.55, -0.17, 1718.76, 8.76),
    -3.0: (1716.96, -0.22, 1715.16, 5.16),
    -5.0: (1714.27, -0.34, 1712.48, 2.48),
    -5.8: (1724.28, -0.38, 1722.49, 12.49),
}

#: Table 2: resolution 1/k → (columns, rows, Mpoints, step at 10 m in mm) over the full field.
TABLE_2 = {
    1: (40960, 17353, 710.7, 1.53),
    2: (20480, 8676, 177.7, 3.07),
    4: (10240, 4338, 44.4, 6.14),
    5: (8192, 3470, 28.4, 7.67),
    8: (5120, 2169, 11.1, 12.27),
}

#: The paper's a-posteriori measurement uncertainty (σ, mm; :data:`troughscan.defaults.MEASUREMENT_SIGMA_MM`)
#: and the 3σ threshold of real deformation (mm), as published.
REAL_DEFORMATION_MM = 9.6
#: The design focal length (mm): :data:`troughscan.defaults.FOCAL_LENGTH_M`.
NOMINAL_FOCAL_LENGTH_MM = FOCAL_LENGTH_M * 1e3

__all__ = [
    "INSPECTION_TABLES",
    "MEASUREMENT_SIGMA_MM",
    "NOMINAL_FOCAL_LENGTH_MM",
    "REAL_DEFORMATION_MM",
    "TABLE_2",
    "TABLE_3",
    "TABLE_5",
    "TABLE_6",
    "TABLE_7",
]
