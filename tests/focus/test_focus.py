"""Strip parabola fits (troughscan.focus) against synthetic rear-face strips with known truth.

The synthetic shell: reflective surface x = x0(z) + (y − y0(z))² / (4 f(z)) in the collector frame,
f varying along z by ~10 mm; the scanned points lie on its rear face, t = 1.6 mm behind along the
3-D surface normal, uniformly in arc length at the paper's density (~9 M points over 12 m × 6.6 m
⇒ 1.1e5 points/m², ~36k points in a 5 cm strip), with Gaussian noise along the normal (3 mm, the
paper's per-scan residual), rib points (0–250 mm behind the shell), +20 mm multipath outliers,
and in the whole-room case floor and wall points.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from troughscan.cli.focus import add_parser as add_focus_subcommand
from troughscan.errors import InputError
from troughscan.focus.parabola import focus_correction, parabola_focus
from troughscan.focus.strips import PAPER_STRIP_Z, strip_focus
from troughscan.geometry.parts import Part

T = 0.0016  # metal 1.5 mm + film 0.1 mm (Table 6)
NOISE = 0.003
HALF_APERTURE = 2.885
DENSITY = 1.1e5  # points / m²
ARC = 6.6  # m, arc length of the aperture


def f_true(z):
    return 1.71 + 0.004 + 0.003 * (z / 6) + 0.005 * (z / 6) ** 2


def y0_true(z):
    return -0.0002 - 0.0001 * z / 6


def x0_true(z):
    return 0.0003 * z / 6


def _dfdz(z, h=1e-4):
    return (f_true(z + h) - f_true(z - h)) / (2 * h)


def rear_strip(rng, z0, n=None, *, width=0.05, noise=NOISE, rib_fraction=0.0, outlier_fraction=0.0):
    """Points of the rear face in ``|z − z0| ≤ width/2`` and their labels (Part values; 9 = outlier)."""
    if n is None:
        n = int(DENSITY * ARC * width)
    ys, need = [], n
    m_max = HALF_APERTURE / (2 * 1.71)
    while need > 0:  # uniform in arc length, by rejection
        y = rng.uniform(-HALF_APERTURE, HALF_APERTURE, 2 * need)
        keep = rng.uniform(size=y.size) < np.sqrt(1 + (y / 3.42) ** 2) / np.sqrt(1 + m_max**2)
        ys.append(y[keep][:need])
        need -= ys[-1].size
    y = np.concatenate(ys)
    z = rng.uniform(z0 - width / 2, z0 + width / 2, n)
    f, u = f_true(z), y - y0_true(z)
    x = x0_true(z) + u * u / (4 * f)
    normal = np.column_stack([np.ones(n), -u / (2 * f), u * u * _dfdz(z) / (4 * f * f)])
    normal /= np.linalg.norm(normal, axis=1)[:, None]  # toward the focus
    d = -T + noise * rng.standard_normal(n)
    label = np.full(n, int(Part.REAR), dtype=np.uint8)
    r = rng.uniform(size=n)
    rib = r < rib_fraction
    out = (r >= rib_fraction) & (r < rib_fraction + outlier_fraction)
    d[rib] = -T - rng.uniform(0.0, 0.25, rib.sum())
    d[out] = -T + 0.020 + noise * rng.standard_normal(out.sum())
    label[rib] = int(Part.RIB)
    label[out] = 9
    return np.column_stack([x, y, z]) + d[:, None] * normal, label


def room_points(rng, z0, n, width=0.05):
    """Floor (y = −3.2 m) and back-wall (x = −6 m) points in the strip."""
    z = rng.uniform(z0 - width / 2, z0 + width / 2, n)
    floor = np.column_stack([rng.uniform(-6, 4, n // 2), np.full(n // 2, -3.2), z[: n // 2]])
    wall = np.column_stack([np.full(n - n // 2, -6.0), rng.uniform(-3.2, 3, n - n // 2), z[n // 2 :]])
    return np.vstack([floor, wall]), np.r_[
        np.full(n // 2, int(Part.FLOOR)), np.full(n - n // 2, int(Part.WALL))
    ].astype(np.uint8)


def paper_cloud(seed, *, noise=NOISE, rib_fraction=0.03, outlier_fraction=0.01, room=2000):
    rng = np.random.default_rng(seed)
    pts, labels = [], []
    for z0 in PAPER_STRIP_Z:
        p, lab = rear_strip(rng, z0, noise=noise, rib_fraction=rib_fraction, outlier_fraction=outlier_fraction)
        q, qlab = room_points(rng, z0, room)
        pts += [p, q]
        labels += [lab, qlab]
    labels = np.concatenate(labels)
    labels[labels == 9] = int(Part.REAR)  # multipath outliers are rear-face returns
    return np.vstack(pts), labels


def _truth(z0):
    return {
        "focal_length_mm": f_true(z0) * 1e3,
        "focus_x_mm": (x0_true(z0) + f_true(z0)) * 1e3,
        "vertex_y_mm": y0_true(z0) * 1e3,
    }


@pytest.fixture(scope="module")
def noisy_cloud():
    return paper_cloud(11)


# --------------------------------------------------------------------------------------------------
# Accuracy
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("use_parts", [False, True])
def test_paper_density_accuracy(noisy_cloud, use_parts):
    """3 mm noise, ribs, outliers, floor and walls: reflective f within 0.5 mm (and 4σ) of truth."""
    cloud, labels = noisy_cloud
    table = strip_focus(cloud, parts=labels if use_parts else None)
    assert len(table) == len(PAPER_STRIP_Z)
    for s in table:
        assert s.ok, s.error
        truth = _truth(s.z_m)
        assert 30000 < s.points_used < 37000
        for key in ("focal_length_mm", "focus_x_mm", "vertex_y_mm"):
            err = getattr(s, key) - truth[key]
            sigma = getattr(s, key.replace("_mm", "_sigma_mm"))
            assert abs(err) < 4 * sigma, (s.z_m, key, err, sigma)
        assert abs(s.focal_length_mm - truth["focal_length_mm"]) < 0.5
        assert 0.05 < s.focal_length_sigma_mm < 0.15  # ≈ 3 mm / √(36k · var(y²)) / (4a²)
        assert s.rms_mm == pytest.approx(NOISE * 1e3, rel=0.05)
        if use_parts:
            assert s.parts_removed > 2000  # floor, wall and rib points dropped by label
        else:
            assert s.parts_removed == 0 and s.outliers_removed > 2000


def test_noise_free_dense_exact():
    """Noise-free rear points (with ribs and outliers mixed in): within 0.05 mm, vertex too."""
    rng = np.random.default_rng(2)
    for z0 in (5.8, -3.0):
        pts, _ = rear_strip(rng, z0, noise=0.0, rib_fraction=0.05, outlier_fraction=0.02)
        s = strip_focus(pts, z=[z0])[0]
        assert s.ok, s.error
        truth = _truth(z0)
        for key in ("focal_length_mm", "focus_x_mm", "vertex_y_mm"):
            assert abs(getattr(s, key) - truth[key]) < 0.05, key
        assert s.rms_mm < 0.01


def test_vertical_fit_reads_half_thickness_long():
    """The paper's naive fit of the rear face reads f ≈ f + t/2: the offset is not a parabola.

    Over the ±2.885 m aperture the offset curve x = y²/(4f) − t·√(1 + (y/2f)²) is flatter than its
    vertex curvature, so the best-fit parabola's excess is 0.44·t rather than t/2; we assert it
    lies in [0.4 t, 0.5 t], while the orthogonal fit on the same points is exact.
    """
    rng = np.random.default_rng(3)
    pts, _ = rear_strip(rng, 1.0, noise=0.0)
    f = f_true(1.0) * 1e3
    naive = strip_focus(pts, z=[1.0], method="vertical")[0]
    exact = strip_focus(pts, z=[1.0], method="orthogonal")[0]
    assert 0.4 * T * 1e3 <= naive.focal_length_mm - f <= 0.5 * T * 1e3
    # in the collector frame the rear vertex is at −t, so with the paper's correction the focus
    # reads (2 − 0.44)·t short (documented in strip_focus)
    focus = _truth(1.0)["focus_x_mm"]
    assert -1.6 * T * 1e3 <= naive.focus_to_trough_mm - focus <= -1.5 * T * 1e3
    assert abs(exact.focal_length_mm - f) < 0.05
    # the paper's corrections are applied to the vertical fit only
    assert naive.focus_to_trough_mm == pytest.approx(naive.focus_x_mm - T * 1e3, abs=1e-9)
    assert exact.focus_to_trough_mm == pytest.approx(exact.focus_x_mm, abs=1e-9)


def test_sigma_is_honest_over_seeds():
    """Over 200 seeds (1500 points a strip, ribs and outliers), error/σ is a standard normal.

    Coverage of ±1σ must lie within 3 binomial standard deviations of 0.6827 (n = 200: ±0.099),
    ±2σ within 3 of 0.9545 (±0.044), for the focal length and the focus x.
    """
    n_seeds = 200
    z0 = 3.0
    truth = _truth(z0)
    errs = {"focal_length_mm": [], "focus_x_mm": []}
    for seed in range(n_seeds):
        pts, _ = rear_strip(np.random.default_rng(1000 + seed), z0, n=1500, rib_fraction=0.05, outlier_fraction=0.02)
        s = strip_focus(pts, z=[z0])[0]
        assert s.ok, s.error
        for key in errs:
            errs[key].append((getattr(s, key) - truth[key]) / getattr(s, key.replace("_mm", "_sigma_mm")))
    for key, e in errs.items():
        e = np.abs(np.array(e))
        for k, p in ((1, 0.6827), (2, 0.9545)):
            tol = 3 * math.sqrt(p * (1 - p) / n_seeds)
            assert abs(np.mean(e < k) - p) <= tol, (key, k, np.mean(e < k))


def test_bootstrap_agrees_with_covariance():
    """Pairs bootstrap σ ≈ covariance σ within 4 × its sampling error 1/√(2B) (B = 200)."""
    rng = np.random.default_rng(5)
    pts, _ = rear_strip(rng, -1.0, n=3000, rib_fraction=0.05, outlier_fraction=0.02)
    s = strip_focus(pts, z=[-1.0], bootstrap=200, seed=7)[0]
    assert s.bootstrap == 200
    tol = 4 / math.sqrt(2 * 200)
    for key in (
        "a_sigma",
        "b_sigma",
        "c_sigma",
        "vertex_y_sigma_mm",
        "focus_x_sigma_mm",
        "focal_length_sigma_mm",
        "delta_x_sigma_mm",
    ):
        boot = getattr(s, key.replace("_sigma", "_sigma_boot"))
        assert boot == pytest.approx(getattr(s, key), rel=tol), key
    again = strip_focus(pts, z=[-1.0], bootstrap=200, seed=7)[0]
    assert again.focal_length_sigma_boot_mm == s.focal_length_sigma_boot_mm  # seeded


# --------------------------------------------------------------------------------------------------
# The paper's formulas and corrections (Table 6)
# --------------------------------------------------------------------------------------------------

# strip: focus x (mm), focus y (mm), z (m), focus-to-trough (mm), focus Δx (mm); metal 1.5 mm,
# film 0.1 mm, alignment displacement 0.197 mm for every strip.
TABLE6 = [
    (1720.35, -0.24, 5.8, 1718.56, 8.56),
    (1718.28, -0.20, 5.0, 1716.49, 6.49),
    (1719.39, -0.09, 3.0, 1717.59, 7.59),
    (1720.60, -0.11, 1.0, 1718.81, 8.81),
    (1720.55, -0.17, -1.0, 1718.76, 8.76),
    (1716.96, -0.22, -3.0, 1715.16, 5.16),
    (1714.27, -0.34, -5.0, 1712.48, 2.48),
    (1724.28, -0.38, -5.8, 1722.49, 12.49),
]


def test_table6_corrections():
    """Table 6's last two columns from its x column.

    The Δx column is reproduced exactly from the focus-to-trough column. The focus-to-trough column
    is x − 1.5 − 0.1 − 0.197 mm computed from x *before* x was rounded to the printed 0.01 mm: six
    of the eight rows are 0.003 mm above the printed x minus 1.797 mm and round up (e.g. strip 1,
    1720.35 − 1.797 = 1718.553, printed 1718.56). So from the printed x we assert agreement within
    the two roundings (0.005 + 0.005 mm), and that a printed x is consistent with each row.
    """
    x, _, z, ftt, dx = (np.array(c) for c in zip(*TABLE6))
    assert tuple(z) == PAPER_STRIP_Z
    ours_ftt, ours_dx = focus_correction(
        x / 1e3, thickness=0.0015 + 0.0001, alignment_displacement=0.000197, nominal_focal_length=1.71
    )
    _, dx_from_ftt = focus_correction(ftt / 1e3, thickness=0.0, alignment_displacement=0.0, nominal_focal_length=1.71)
    np.testing.assert_allclose(dx_from_ftt * 1e3, dx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours_ftt * 1e3, x - 1.797, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours_ftt * 1e3, ftt, rtol=0, atol=0.01 + 1e-9)
    np.testing.assert_allclose(ours_dx * 1e3, dx, rtol=0, atol=0.01 + 1e-9)
    # some unrounded x in [x − 0.005, x + 0.005) gives the printed value after rounding
    lo, hi = x - 0.005 - 1.797, x + 0.005 - 1.797
    assert np.all((ftt + 0.005 > lo) & (ftt - 0.005 < hi))


def test_parabola_focus_formulas():
    """Vertex y = −b/(2a), focus x = (1 − b² + 4ac)/(4a), f = 1/(4a) on a shifted parabola."""
    f, y0, x0 = 1.71, 0.3, -0.02
    a, b, c = 1 / (4 * f), -2 * y0 / (4 * f), x0 + y0**2 / (4 * f)
    g = parabola_focus(a, b, c)
    assert float(g["vertex_y"]) == pytest.approx(y0)
    assert float(g["vertex_x"]) == pytest.approx(x0)
    assert float(g["focal_length"]) == pytest.approx(f)
    assert float(g["focus_x"]) == pytest.approx(x0 + f)
    assert float(g["focus_y"]) == pytest.approx(y0)


def test_corrections_applied_by_strip_focus():
    rng = np.random.default_rng(4)
    pts, _ = rear_strip(rng, 1.0, n=4000)
    for method, thickness in (("orthogonal", 0.0), ("vertical", T)):
        s = strip_focus(pts, z=[1.0], method=method, alignment_displacement=0.000197, nominal_focal_length=1.71)[0]
        assert s.focus_to_trough_mm == pytest.approx(s.focus_x_mm - (thickness + 0.000197) * 1e3)
        assert s.delta_x_mm == pytest.approx(s.focus_to_trough_mm - 1710.0)
        assert s.delta_x_sigma_mm == s.focus_x_sigma_mm


# --------------------------------------------------------------------------------------------------
# Bad input: per-strip errors, never a made-up focus; InputError for malformed arguments
# --------------------------------------------------------------------------------------------------


def _assert_failed(s, words):
    assert not s.ok and any(w in s.error for w in words), s.error
    assert s.points_used == 0
    row = s.to_json_dict()
    for key in (
        "a",
        "b",
        "c",
        "vertex_y_mm",
        "focus_x_mm",
        "focal_length_mm",
        "focal_length_sigma_mm",
        "focus_to_trough_mm",
        "delta_x_mm",
    ):
        assert row[key] is None and math.isnan(getattr(s, key))


def test_bad_strips_are_reported_not_invented():
    rng = np.random.default_rng(6)
    good, _ = rear_strip(rng, 1.0, n=3000)
    few, _ = rear_strip(rng, 3.0, n=20)
    ys = rng.uniform(-0.25, 0.25, 500)  # convex: passes the gate near the vertex, a < 0
    convex = np.column_stack([-0.5 * ys**2, ys, rng.uniform(4.975, 5.025, 500)])
    table = strip_focus(np.vstack([good, few, convex]), z=[1.0, 3.0, 5.0, -5.0])
    assert table[0].ok
    _assert_failed(table[1], ["too few points"])
    _assert_failed(table[2], ["a = ", "≤ 0"])
    _assert_failed(table[3], ["empty z range"])
    assert table[1].points_in_strip == 20


def test_cloud_not_in_collector_frame():
    """The same strip seen in a scanner-like frame (z up, 5 m away): no parabola, and the call says to
    align first instead of returning rows of errors; a flat surface is refused the same way."""
    rng = np.random.default_rng(7)
    pts, _ = rear_strip(rng, 1.0, n=3000)
    scanner = np.column_stack([pts[:, 0] + 5.0, pts[:, 2], pts[:, 1]])  # y ↔ z, shifted
    with pytest.raises(InputError, match="no strip could be fitted.*Align it to the reference first") as info:
        strip_focus(scanner, z=[-1.0, 0.0, 1.0], width=0.5)
    assert info.value.argument == "cloud"
    flat = np.column_stack([np.zeros(3000), rng.uniform(-2.8, 2.8, 3000), rng.uniform(0.98, 1.02, 3000)])
    with pytest.raises(InputError, match="collector frame"):
        strip_focus(flat, z=[1.0])  # a ≈ 0: f → ∞ is refused
    # Opted out, the same cloud gives rows of errors, never numbers.
    for s in strip_focus(scanner, z=[-1.0, 0.0, 1.0], width=0.5, check_frame=False):
        _assert_failed(s, ["no parabola", "empty z range", "too few points"])


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(cloud=np.zeros((10, 2))), "cloud"),
        (dict(cloud=np.full((10, 3), np.nan)), "cloud"),
        (dict(z=[]), "z"),
        (dict(z=[1.0, np.inf]), "z"),
        (dict(width=0.0), "width"),
        (dict(nominal_focal_length=-1.71), "nominal_focal_length"),
        (dict(rear_offset=-0.001), "rear_offset"),
        (dict(method="least-squares"), "method"),
        (dict(parts=np.zeros(3, dtype=np.uint8)), "parts"),
        (dict(parts=np.zeros(100, dtype=float)), "parts"),
        (dict(sigma_clip=0.0), "sigma_clip"),
        (dict(bootstrap=-1), "bootstrap"),
    ],
)
def test_malformed_arguments_raise(kwargs, argument):
    args = dict(cloud=np.zeros((100, 3)))
    args.update(kwargs)
    with pytest.raises(InputError) as info:
        strip_focus(args.pop("cloud"), **args)
    assert info.value.argument == argument


# --------------------------------------------------------------------------------------------------
# Outputs: JSON, CSV, figures, CLI
# --------------------------------------------------------------------------------------------------

ISSUE_KEYS = [
    "z_m",
    "points_used",
    "outliers_removed",
    "a",
    "b",
    "c",
    "vertex_y_mm",
    "focus_x_mm",
    "focus_y_mm",
    "focal_length_mm",
    "focal_length_sigma_mm",
    "focus_to_trough_mm",
    "delta_x_mm",
]


def test_cli_writes_json_csv_and_figures(tmp_path):
    from troughscan.io.ply import write_points_ply

    rng = np.random.default_rng(8)
    a, la = rear_strip(rng, 1.0, n=3000, rib_fraction=0.05)
    b, lb = rear_strip(rng, -3.0, n=3000, rib_fraction=0.05)
    la[la == 9], lb[lb == 9] = int(Part.REAR), int(Part.REAR)
    cloud_path = tmp_path / "cloud.ply"
    write_points_ply(cloud_path, np.vstack([a, b]), {"part": np.r_[la, lb]})

    parser = argparse.ArgumentParser(prog="troughscan")
    add_focus_subcommand(parser.add_subparsers(dest="command"))
    out = tmp_path / "out"
    args = parser.parse_args(
        ["focus", str(cloud_path), "--out", str(out), "--z=-3,1,4", "--alignment-displacement", "0.000197"]
    )
    assert args.func(args) == 1  # the strip at z = 4 m is empty

    doc = json.loads((out / "focus.json").read_text())
    rows = doc["strips"]
    assert [r["z_m"] for r in rows] == [-3.0, 1.0, 4.0]
    for r in rows:
        assert list(r)[: len(ISSUE_KEYS)] == ISSUE_KEYS and "error" in r
    assert rows[0]["error"] is None and rows[0]["parts_removed"] > 0
    assert abs(rows[1]["focal_length_mm"] - f_true(1.0) * 1e3) < 1.0
    assert rows[1]["delta_x_mm"] == pytest.approx(rows[1]["focus_x_mm"] - 0.197 - 1710.0)
    assert "empty z range" in rows[2]["error"] and rows[2]["focus_x_mm"] is None

    lines = (out / "focus.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[: len(ISSUE_KEYS)] == ISSUE_KEYS and len(lines) == 4
    for name in ("focus_strip1.png", "focus_strip2.png", "focus_strip3.png", "focus_delta_x.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob(".*.tmp"))  # atomic writes leave nothing behind


def test_strip_figures_drawn_on_one_canvas_are_the_figures_drawn_afresh(tmp_path):
    """save_focus_figures draws the fitted strips one after another on one figure: each file has the
    pixels of strip_figure(fit) on a new figure, a strip that could not be fitted (z = 4 m, empty)
    between them included, and no strip shows its predecessor's points or legend."""
    import io

    from PIL import Image

    from troughscan.focus.figures import save_focus_figures, strip_figure
    from troughscan.io.figures import figure_png

    rng = np.random.default_rng(9)
    cloud = np.vstack([rear_strip(rng, z0, n=2500)[0] for z0 in (-3.0, 1.0, 5.0)])
    table = strip_focus(cloud, z=[-3.0, 1.0, 4.0, 5.0])
    assert [s.ok for s in table] == [True, True, False, True]
    paths = save_focus_figures(table, tmp_path, name="synthetic")

    def rgb(data):
        with Image.open(io.BytesIO(data)) as im:
            return np.asarray(im.convert("RGB"))

    drawn = [rgb(paths[f"strip{i}"].read_bytes()) for i in range(1, 5)]
    for i, (fit, pixels) in enumerate(zip(table, drawn, strict=True), 1):
        title = f"synthetic: strip{i}: z = {fit.z_m:g} m ({fit.method} fit)"
        assert np.array_equal(pixels, rgb(figure_png(strip_figure(fit, title=title)))), i
    assert not np.array_equal(drawn[0], drawn[1])


# --------------------------------------------------------------------------------------------------
# Plausibility: a cloud out of the collector frame, a width that cannot be meant, progress
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_strips():
    rng = np.random.default_rng(21)
    a, _ = rear_strip(rng, 1.0, n=4000)
    b, _ = rear_strip(rng, -3.0, n=4000)
    return np.vstack([a, b])


def test_width_in_the_wrong_unit_is_refused(two_strips):
    """`--width 50` meant as mm is 50 m, wider than the whole cloud; 0.05 mm is narrower than the
    point spacing (4000 points over 6.6 m × 5 cm: ≈ 9 mm)."""
    for width, words in ((50.0, "wider than the whole cloud"), (5e-5, "narrower than the point spacing")):
        with pytest.raises(InputError, match=words) as info:
            strip_focus(two_strips, z=[1.0, -3.0], width=width)
        assert info.value.argument == "width"
    assert all(s.ok for s in strip_focus(two_strips, z=[1.0, -3.0], width=0.05))


@pytest.mark.parametrize(
    "move, words",
    [
        (lambda p: p + [0.093, 0.0, 0.0], "vertex x"),  # the issue's Δx = −93 mm, the other way
        (lambda p: p @ np.array([[1, 0.026, 0], [-0.026, 1, 0], [0, 0, 1]]).T, "vertex y"),  # 1.5° about z
        (lambda p: p * [1.0, 1.1, 1.0], "focal length"),  # a collector 10 % wider: f × 1.21
    ],
)
def test_a_cloud_out_of_the_collector_frame_is_refused(two_strips, move, words):
    """Moved by 9 cm, turned by 1.5° or of another shape, the strips still find a parabola within the
    gate; the frame check refuses them (limits 20 mm, 50 mm, 5 %) with the hint to align first."""
    with pytest.raises(InputError, match=f"{words}.*Align it to the reference first") as info:
        strip_focus(move(two_strips), z=[1.0, -3.0])
    assert info.value.argument == "cloud"
    assert all(s.ok for s in strip_focus(move(two_strips), z=[1.0, -3.0], check_frame=False))


def test_a_strip_scattering_beyond_3_sigma_is_refused():
    """15 mm noise (the RMS limit is 3 × 3.2 mm) is not a trough's scan."""
    pts, _ = rear_strip(np.random.default_rng(22), 1.0, n=6000, noise=0.015)
    with pytest.raises(InputError, match="residual RMS"):
        strip_focus(pts, z=[1.0], sigma_clip=None)


def test_progress_is_reported_per_strip(two_strips):
    calls = []
    strip_focus(two_strips, z=[1.0, -3.0, 5.0], progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 3), (2, 3), (3, 3)]


def test_the_strips_do_not_depend_on_the_number_of_threads(noisy_cloud, monkeypatch):
    cloud, parts = noisy_cloud
    kw = dict(parts=parts, bootstrap=20)
    threaded = strip_focus(cloud, **kw)
    monkeypatch.setattr("troughscan.focus.strips.os.cpu_count", lambda: 1)
    serial = strip_focus(cloud, **kw)
    assert len(threaded.strips) == len(serial.strips) > 1
    for a, b in zip(threaded.strips, serial.strips):
        assert (a.z_m, a.error, a.points_used) == (b.z_m, b.error, b.points_used)
        assert a.focal_length_mm == b.focal_length_mm and a.focus_x_sigma_boot_mm == b.focus_x_sigma_boot_mm
