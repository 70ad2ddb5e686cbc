"""The surface model on the paper's 9 M-point cloud: ``troughscan.fit_surface`` (time, peak memory)
beside scikit-learn's GaussianProcessRegressor on a subsample it can handle, both scored against
the planted truth, with the machine index (Open3D's ray rate from bench_raycast.py) in the same run.

    bash benchmarks/setup_env.sh && benchmarks/.venv/bin/python benchmarks/bench_surface.py

The cloud: the prototype's rear face (5.77 × 12 m) at the paper's density (9 M points), 3 mm noise
along the normal, 0.5 % multipath outliers (+5…+20 mm), points on the ribs' faces; the planted
field: waviness (1.5 m across, 4 m along, 1.5 mm), two dents (−6 and −8 mm, radius 0.25 m), a
focal-length change growing along z and a small twist. Each fit runs in a fresh process so its
peak RSS (``resource``) is measured above the loaded cloud.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests" / "surface"))

from synth import PAPER_DENSITY, PAPER_SIGMA, dent, focal_change, rear_cloud, total, twist, waviness  # noqa: E402

import troughscan as ts  # noqa: E402

SPACING = 0.05
SKLEARN_POINTS = 2000


def planted(collector):
    return total(
        waviness(0.0015, 1.5, 4.0),
        dent(0.006, 1.2, -3.3, 0.25),
        dent(0.008, -1.0, 2.5, 0.3),
        focal_change(collector, lambda Z: (0.004 + 0.0005 * Z, 0.0005 + 0 * Z)),
        twist(2e-5),
    )


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _truth_grid(collector, field):
    y = np.linspace(-collector.aperture / 2, collector.aperture / 2, int(np.ceil(collector.aperture / SPACING)) + 1)
    z = np.linspace(-collector.length / 2, collector.length / 2, int(np.ceil(collector.length / SPACING)) + 1)
    Y, Z = np.meshgrid(y, z, indexing="ij")
    d, dy, dz = field(Y, Z)
    c = 1 / np.sqrt(1 + (Y / (2 * collector.focal_length)) ** 2)
    return y, z, Y, Z, d, 1e3 * c * dy, 1e3 * dz


def _score(collector, field, d_est, sdx_est, sdy_est, inner_margin=0.15):
    y, z, Y, Z, d, sdx, sdy = _truth_grid(collector, field)
    inner = (np.abs(Y) < collector.aperture / 2 - inner_margin) & (np.abs(Z) < collector.length / 2 - inner_margin)
    rms = lambda e: float(np.sqrt(np.mean(e[inner] ** 2)))  # noqa: E731
    return {
        "deviation_rms_error_mm": 1e3 * rms(d_est - d),
        "sdx_rms_error_mrad": rms(sdx_est - sdx),
        "sdy_rms_error_mrad": rms(sdy_est - sdy),
        "true_sdx_rms_mrad": rms(sdx),
    }


def fit_troughscan(path: Path) -> dict:
    collector = ts.Collector.paper_prototype()
    pts = np.load(path)
    base = _rss_mb()
    t0 = time.perf_counter()
    model = ts.fit_surface(pts, collector)
    t_fit = time.perf_counter() - t0
    g = model.grid(SPACING)
    sd, sy, sz = model.grid_sigma(SPACING)
    c = model._cos_phi(g.y)[:, None]
    y, z, Y, Z, d, sdx, sdy = _truth_grid(collector, planted(collector))
    inner = (np.abs(Y) < collector.aperture / 2 - 0.15) & (np.abs(Z) < collector.length / 2 - 0.15)
    cover = {}
    for name, est, tru, s in (
        ("d", g.deviation, d, sd),
        ("sdx", 1e3 * c * g.slope_y, sdx, 1e3 * c * sy),
        ("sdy", 1e3 * g.slope_z, sdy, 1e3 * sz),
    ):
        e = np.abs(est - tru)[inner] / s[inner]
        cover[name] = {"within_1sigma": float(np.mean(e < 1)), "within_2sigma": float(np.mean(e < 2))}
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = {
        "points": int(pts.shape[0]),
        "fit_s": t_fit,
        "peak_rss_above_cloud_mb": peak - base,
        "basis_functions": model.basis.size,
        "likelihood_evaluations": model.info["likelihood_evaluations"],
        "kernel": model.kernel.to_dict(),
        "noise_sigma_mm": 1e3 * model.noise_var**0.5,
        "coverage": cover,
        "median_sigma_sdx_mrad": float(np.median((1e3 * c * sy)[inner])),
        **_score(collector, planted(collector), g.deviation, 1e3 * c * g.slope_y, 1e3 * g.slope_z),
    }
    stats = model.statistics()
    out["sdx_rms_mrad"] = [stats["module"]["sdx_rms_mrad"], stats["module"]["sdx_rms_sigma_mrad"]]
    return out


def fit_sklearn(path: Path) -> dict:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    collector = ts.Collector.paper_prototype()
    pts = np.load(path)
    rng = np.random.default_rng(0)
    sub = pts[rng.choice(pts.shape[0], SKLEARN_POINTS, replace=False)]
    ys, zs, h = collector.surface_coordinates(sub)
    d = h + collector.rear_offset
    keep = np.abs(d - np.median(d)) < 0.02  # what a user would do: drop ribs and gross outliers
    Xtr, dtr = np.column_stack([ys, zs])[keep], d[keep]
    base = _rss_mb()
    # the bounds a user would set for a trough (lengthscales 5 cm … 20 m); sklearn's defaults (1e-5 …)
    # let the search collapse onto a white-noise fit at this point spacing
    kernel = ConstantKernel(1.0) * Matern([1.0, 1.0], length_scale_bounds=(0.05, 20.0), nu=2.5) + WhiteKernel(
        0.5, noise_level_bounds=(1e-3, 10.0)
    )
    gpr = GaussianProcessRegressor(kernel, normalize_y=True, random_state=0)
    t0 = time.perf_counter()
    gpr.fit(Xtr, dtr)
    t_fit = time.perf_counter() - t0
    y, z, Y, Z, *_ = _truth_grid(collector, planted(collector))
    t0 = time.perf_counter()
    D = gpr.predict(np.column_stack([Y.ravel(), Z.ravel()])).reshape(Y.shape)
    t_pred = time.perf_counter() - t0
    c = 1 / np.sqrt(1 + (Y / (2 * collector.focal_length)) ** 2)
    sdx = 1e3 * c * np.gradient(D, y, axis=0)
    sdy = 1e3 * np.gradient(D, z, axis=1)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "points": int(Xtr.shape[0]),
        "fit_s": t_fit,
        "predict_s": t_pred,
        "peak_rss_above_cloud_mb": peak - base,
        "kernel": str(gpr.kernel_),
        **_score(collector, planted(collector), D, sdx, sdy),
    }


def machine_index() -> str:
    """bench_raycast.py's Open3D line (rays/s), run in this benchmark's run."""
    r = subprocess.run([sys.executable, str(HERE / "bench_raycast.py")], capture_output=True, text=True, check=False)
    for line in r.stdout.splitlines():
        if "Open3D RaycastingScene" in line:
            return line.strip()
    return f"bench_raycast.py failed: {r.stderr.strip()[-300:]}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", choices=["troughscan", "sklearn"])
    ap.add_argument("--cloud")
    ap.add_argument("--no-index", action="store_true", help="skip the machine index")
    args = ap.parse_args()
    if args.child:
        fn = fit_troughscan if args.child == "troughscan" else fit_sklearn
        print(json.dumps(fn(Path(args.cloud))))
        return
    collector = ts.Collector.paper_prototype()
    with tempfile.TemporaryDirectory() as tmp:
        cloud = Path(tmp) / "cloud.npy"
        t0 = time.perf_counter()
        pts, _ = rear_cloud(collector, planted(collector), seed=0, density=PAPER_DENSITY, sigma=PAPER_SIGMA)
        np.save(cloud, pts)
        print(f"cloud: {pts.shape[0]:,} points ({pts.nbytes / 1e6:.0f} MB), made in {time.perf_counter() - t0:.1f} s")
        del pts
        results = {}
        for who in ("troughscan", "sklearn"):
            r = subprocess.run(
                [sys.executable, __file__, "--child", who, "--cloud", str(cloud)], capture_output=True, text=True
            )
            if r.returncode != 0:
                print(f"{who} failed:\n{r.stderr[-2000:]}")
                continue
            results[who] = json.loads(r.stdout.strip().splitlines()[-1])
    for who, res in results.items():
        print(f"--- {who}")
        for k, v in res.items():
            print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")
    if not args.no_index:
        print("machine index:", machine_index())


if __name__ == "__main__":
    main()
