"""Validation of troughscan's intercept factor against NREL SolTrace (issue 14, item 5b).

1. SolTrace alone reproduces the task's reference numbers — 5.77 m aperture, f = 1.71 m, 70 mm
   tube, pillbox 4.65 mrad, slope error σ = 2 / 3 / 4 mrad per axis: γ = 0.9988 / 0.9851 / 0.9474 —
   from troughscan's SolTrace export of the design trough (one 12 m strip, exact for the
   z-invariant design; the tube 1 m longer at each end so that, like the reference, no ray is lost
   past its ends), which shows the build, the export's geometry and its sun/optics conventions.
2. The same exported system traced by SolTrace's core and by troughscan's tracer
   (``troughscan.optics.intercept_factor``) for (a) the design trough with a 3 mrad slope error,
   and with a Buie sun (CSR 0.1) and 2 mrad (one 12 m strip: exact for the design), and (b) a
   measured-like surface — the demo's planted gravity case (the as-built trough: focal-length
   changes, dents, gravity sag; ``collector.planted_surface``; strips of 0.25 m) — with no added
   slope error and with 2 mrad; same sun, receiver (end losses counted by both), optics. Pass: |Δγ| ≤ 0.3 % absolute or
   ≤ 3 combined standard errors. Prints both γ, the difference and both rates (rays/s, SolTrace
   single-threaded, troughscan on all cores).

    PYTHONPATH=python python benchmarks/validate_soltrace.py [--rays 1e6] [--strip-width 0.25]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _soltrace  # noqa: E402

REFERENCE = {2e-3: 0.9988, 3e-3: 0.9851, 4e-3: 0.9474}
TOLERANCE_ABS = 3e-3


def _system(slope_error: float, receiver_length=None, **kw):
    """The task's system: pillbox 4.65 mrad, 70 mm tube on the focal line (the mirror's length, or
    ``receiver_length`` centred on it), reflectivity 1, ``slope_error`` σ per axis (rad)."""
    from troughscan.optics import MirrorOptics, OpticalSetup, Receiver, Sun

    length = None if receiver_length is None else (-receiver_length / 2, receiver_length / 2)
    receiver = Receiver(diameter=0.07, length=length)
    mirror = MirrorOptics(reflectivity=1.0, slope_error=slope_error)
    return OpticalSetup(Sun.pillbox(4.65e-3), receiver, mirror, incidence=0.0, tracking_error=0.0, **kw)


def reference(rays: int, seed: int, folder: Path) -> bool:
    from troughscan.collector import Collector
    from troughscan.io.soltrace import write_soltrace
    from troughscan.surface.grid import DeviationGrid

    design = DeviationGrid.design(Collector(), spacing=0.05)
    print(f"1. SolTrace alone, design trough, {rays:.0e} rays (receiver 14 m: no end losses, as the reference)")
    ok = True
    for sigma, expected in REFERENCE.items():
        system = _system(slope_error=sigma, receiver_length=14.0, rays=rays, seed=seed)
        path = write_soltrace(folder / f"reference_{1e3 * sigma:.0f}mrad.stinput", design, system, strip_width=12.0)
        run = _soltrace.trace(path.stinput)
        # the reference is given to 4 decimals: ± 5e-5 beside the Monte-Carlo error
        bound = 3 * run.sigma + 5e-5
        passed = abs(run.intercept_factor - expected) <= bound
        ok &= passed
        print(
            f"   σ {1e3 * sigma:.0f} mrad: SolTrace γ = {run.intercept_factor:.5f} ± {run.sigma:.5f}, reference "
            f"{expected:.4f}, Δ = {run.intercept_factor - expected:+.5f} (bound {bound:.5f}) "
            f"{'ok' if passed else 'FAIL'}; {run.rays_per_second:.3g} rays/s"
        )
    return ok


def compare(name: str, grid, system, strip_width: float, folder: Path) -> bool:
    from troughscan.io.soltrace import write_soltrace
    from troughscan.optics import intercept_factor

    export = write_soltrace(folder / f"{name}.stinput", grid, system, strip_width=strip_width)
    st = _soltrace.trace(export.stinput)
    t0 = time.perf_counter()
    ts = intercept_factor(
        grid,
        sun=system.sun,
        rays=system.rays,
        seed=system.seed,
        slope_error=system.mirror.slope_error,
        receiver=system.receiver,
        curves=False,
    )
    wall = time.perf_counter() - t0
    diff = ts.gamma - st.intercept_factor
    combined = math.hypot(ts.gamma_se, st.sigma)
    passed = abs(diff) <= TOLERANCE_ABS or abs(diff) <= 3 * combined
    print(
        f"   {name}: SolTrace γ = {st.intercept_factor:.5f} ± {st.sigma:.5f} ({len(export.surface_files)} strips, "
        f"{st.rays_per_second:.3g} rays/s, {st.seconds:.1f} s) | troughscan γ = {ts.gamma:.5f} ± {ts.gamma_se:.5f} "
        f"({ts.rays_per_second:.3g} rays/s; {wall:.1f} s with the design's trace) | Δ = {diff:+.5f} "
        f"= {abs(diff) / combined:.1f} σ {'ok' if passed else 'FAIL'}"
    )
    return passed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=float, default=1e6, help="rays per trace (SolTrace: mirror hits)")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--strip-width", type=float, default=0.25, help="SolTrace strip length along z (m)")
    ap.add_argument("--skip-reference", action="store_true")
    ap.add_argument("--reference-only", action="store_true")
    args = ap.parse_args(argv)
    rays = int(args.rays)
    _soltrace.build()
    ok = True
    with tempfile.TemporaryDirectory(prefix="validate_soltrace_") as tmp:
        folder = Path(tmp)
        if not args.skip_reference:
            ok &= reference(rays, args.seed, folder)
        if not args.reference_only:
            from troughscan.collector import AsBuilt, Collector, LoadCase
            from troughscan.collector.planted_surface import planted_surface
            from troughscan.optics import Sun
            from troughscan.surface.grid import DeviationGrid

            collector = Collector()
            design = DeviationGrid.design(collector, spacing=0.05)
            measured = planted_surface(collector, AsBuilt().load(LoadCase.gravity()), spacing=0.05)
            print(
                f"2. SolTrace vs troughscan, same export, {rays:.0e} rays, receiver = the mirror's 12 m "
                f"(end losses counted), pass |Δγ| ≤ {TOLERANCE_ABS:.1%} or 3 σ"
            )
            # The design is z-invariant: one 12 m strip is exact for it (and SolTrace's fastest model).
            cases = [
                ("design_3mrad", design, 3e-3, None, design.z[-1] - design.z[0]),
                ("design_buie_csr0.1_2mrad", design, 2e-3, Sun.buie(0.1), design.z[-1] - design.z[0]),
                ("planted_gravity", measured, 0.0, None, args.strip_width),
                ("planted_gravity_2mrad", measured, 2e-3, None, args.strip_width),
            ]
            for name, grid, sigma, sun, strip_width in cases:
                system = _system(slope_error=sigma, rays=rays, seed=args.seed)
                if sun is not None:
                    system = dataclasses.replace(system, sun=sun)
                ok &= compare(name, grid, system, strip_width, folder)
    print("all within tolerance" if ok else "SOME CASES OUT OF TOLERANCE")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
