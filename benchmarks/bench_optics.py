"""The intercept-factor ray tracer: troughscan vs NREL SolTrace's core (coretrace, built from its
source by benchmarks/_soltrace.py) on the same trough — 5.77 m aperture, f = 1.71 m, 12 m long,
70 mm receiver on the focal line, a perfect parabola, pillbox (4.65 mrad) and Buie (CSR 0.1) suns —
with the machine index (Open3D RaycastingScene rays/s on bench_raycast.py's scene) in the same run.

    bash benchmarks/setup_env.sh && benchmarks/.venv/bin/python benchmarks/bench_optics.py [--rays 1e7]

Prints rays/s of each, their ratio and γ of each (they trace the same system, so γ agrees within the
combined Monte-Carlo errors).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _anchors import best_of, machine_index  # noqa: E402
from troughscan.optics import MirrorOptics, Receiver, Sun, trace  # noqa: E402
from troughscan.surface import DeviationGrid  # noqa: E402

F, APERTURE, LENGTH, DIAMETER = 1.71, 5.77, 12.0, 0.07


def design_grid() -> DeviationGrid:
    zero = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731
    return DeviationGrid.from_function(zero, focal_length=F, aperture=APERTURE, length=LENGTH, label="design")


def troughscan_rate(sun: Sun, rays: int, slope_error: float, repeat: int):
    grid = design_grid()
    receiver = Receiver(diameter=DIAMETER)
    from troughscan.optics.trace import prepare_surface

    surface = prepare_surface(grid)
    t, tally = best_of(
        lambda: trace(
            grid,
            sun=sun,
            receiver=receiver,
            rays=rays,
            seed=1,
            mirror=MirrorOptics(slope_error=slope_error),
            surface=surface,
        ),
        repeat,
    )
    # rays on the mirror per second, as SolTrace counts its rays (drawn rays are 0.1 % more)
    return tally.on_mirror / t, t, tally


def soltrace_rate(sun: Sun, rays: int, slope_error: float):
    """SolTrace's core on the same system via benchmarks/_soltrace.py (H3's module); None when it
    is not available here."""
    try:
        import _soltrace
    except ImportError as exc:
        print(f"SolTrace: benchmarks/_soltrace.py not importable ({exc})")
        return None
    return _soltrace.trace_trough(
        aperture=APERTURE,
        focal_length=F,
        length=LENGTH,
        receiver_diameter=DIAMETER,
        sun=sun.shape,
        sun_parameter=sun.parameter,
        slope_error=slope_error,
        rays=rays,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rays", type=float, default=1e7)
    ap.add_argument("--soltrace-rays", type=float, default=1e6, help="SolTrace is ~20-500x slower")
    ap.add_argument("--slope-error", type=float, default=2.0, help="mrad, per axis")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-machine-index", action="store_true")
    args = ap.parse_args()
    rays = int(args.rays)
    sigma = 1e-3 * args.slope_error
    threads = os.environ.get("RAYON_NUM_THREADS", str(os.cpu_count()))
    print(
        f"trough {APERTURE} m x {LENGTH} m, f {F} m, receiver {DIAMETER * 1e3:g} mm, "
        f"slope error {args.slope_error} mrad"
    )
    if not args.no_machine_index:
        print(f"machine index: Open3D RaycastingScene {machine_index():.3e} rays/s (bench_raycast.py scene)")
    for sun in (Sun.pillbox(), Sun.buie(0.1)):
        rate, seconds, tally = troughscan_rate(sun, rays, sigma, args.repeat)
        print(
            f"troughscan {sun.describe():24s}: {rate:10.3e} rays/s ({rays:.0e} rays in {seconds:.2f} s, "
            f"{threads} threads), γ = {tally.gamma:.5f} ± {tally.gamma_se:.5f}"
        )
        st = soltrace_rate(sun, int(args.soltrace_rays), sigma)
        if st is not None:
            st_rate = st["rays_per_second"]
            st_gamma = st["intercept_factor"]
            st_se = math.sqrt(max(st_gamma * (1 - st_gamma), 0) / st["rays"])
            z = abs(tally.gamma - st_gamma) / max(math.hypot(tally.gamma_se, st_se), 1e-12)
            print(
                f"SolTrace   {sun.describe():24s}: {st_rate:10.3e} rays/s ({st['rays']:.0e} rays), "
                f"γ = {st_gamma:.5f} ± {st_se:.5f}; ratio troughscan / SolTrace = {rate / st_rate:.1f}x; "
                f"γ difference {tally.gamma - st_gamma:+.5f} ({z:.1f} combined SE)"
            )


if __name__ == "__main__":
    main()
