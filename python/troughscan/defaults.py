"""The defaults every stage shares, in one place: the design collector (the paper's prototype),
the measurement uncertainty the study establishes, and the iteration limits of the solvers.

Metres in code; the uncertainty is in millimetres, as reported (paper §3.2.1).
"""

#: Nominal focal length of the reflective surface ``x = y²/(4f)`` (m), paper §2.
FOCAL_LENGTH_M = 1.710

#: Reflective film thickness (m), Table 6.
FILM_THICKNESS_M = 0.0001

#: Metal panel thickness (m), §3.1.1 and Table 6.
METAL_THICKNESS_M = 0.0015

#: The scanned rear face lies film + metal behind the reflective face (m).
REAR_OFFSET_M = FILM_THICKNESS_M + METAL_THICKNESS_M

#: A-posteriori 1σ measurement uncertainty of the registered campaign (mm): Table 3's "lower
#: than 3.2 mm"; 3σ ≈ 9.6 mm marks a real deformation.
MEASUREMENT_SIGMA_MM = 3.2

#: Best-fit gate of the inspection (m): points farther than ±20 cm from the reference are left out
#: (paper §4.1.1).
INSPECTION_GATE_M = 0.20

#: Reporting range of the inspection's statistics (m): the paper's Tables 5/7 read Max/Min Error
#: ±20.00 mm, so its inspection software reported the points within ±20 mm, while the best-fit
#: used every point within the gate (paper §4.1.1, Tables 5 and 7).
INSPECTION_REPORTING_RANGE_M = 0.020

#: Iteration limit of one ICP run.
ICP_MAX_ITERATIONS = 100

#: Iteration limit of the inspection's best-fit (the paper's converged after 59 and 26).
BESTFIT_MAX_ITERATIONS = 500
