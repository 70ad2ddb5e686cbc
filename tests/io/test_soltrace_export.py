"""The SolTrace export read back with a reader written here from the format as SolTrace's own reader
(coretrace's ``strace/main.cpp``, ``ReadSurfaceFile``) defines it: the same geometry, sun and
optics come back, explicitly."""

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from troughscan.collector import Collector
from troughscan.errors import InputError
from troughscan.io.soltrace import write_soltrace
from troughscan.optics import MirrorOptics, OpticalSetup, Receiver, Sun, buie_radiance
from troughscan.surface.grid import DeviationGrid

F = 1.71


# The optics stage's defaults (pillbox 4.65 mrad, 70 mm tube on the focal line, mirror 1/0/0, 1e6 rays, seed 0).
setup = OpticalSetup


# ---------------------------------------------------------------- a minimal reader of the format
def read_stinput(path):
    """Sun, optics, stages and the TRACE line of a .stinput, as strace's read_system walks it."""
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# SOLTRACE VERSION ") and lines[0].endswith(" INPUT FILE")
    it = iter(lines[1:])
    sun = next(it).split("\t")
    assert sun[0] == "SUN" and sun[1] == "PTSRC" and sun[3] == "SHAPE" and sun[5] == "SIGMA" and sun[7] == "HALFWIDTH"
    xyz = next(it).split("\t")
    assert xyz[0] == "XYZ" and xyz[4] == "USELDH" and xyz[5] == "0"
    n_user = int(next(it).split("\t")[1])
    user = np.array([[float(v) for v in next(it).split("\t")] for _ in range(n_user)]).reshape(-1, 2)
    out = {
        "sun": {"shape": sun[4], "sigma": float(sun[6]), "halfwidth": float(sun[8]), "user": user},
        "sun_xyz": np.array([float(v) for v in xyz[1:4]]),
    }
    head = next(it).split("\t")
    assert head[0] == "OPTICS LIST COUNT"
    optics = {}
    for _ in range(int(head[1])):
        pair = next(it)
        assert pair.startswith("OPTICAL PAIR\t")
        faces = []
        for _ in range(2):
            parts = next(it).split("\t")
            assert len(parts) >= 15, "SolTrace needs at least 15 optical fields"
            assert int(parts[15]) == 0 and int(parts[17]) == 0, "no reflectivity/transmissivity tables"
            faces.append(
                {
                    "dist": parts[1],
                    "reflectivity": float(parts[5]),
                    "transmissivity": float(parts[6]),
                    "slope_mrad": float(parts[7]),
                    "spec_mrad": float(parts[8]),
                }
            )
        optics[pair[len("OPTICAL PAIR\t") :]] = faces
    out["optics"] = optics
    head = next(it).split("\t")
    assert head[0] == "STAGE LIST COUNT"
    stages = []
    for _ in range(int(head[1])):
        s = next(it).split("\t")
        assert s[0] == "STAGE" and s[1] == "XYZ" and s[5] == "AIM" and s[9] == "ZROT" and s[13] == "MULTIHIT"
        stage = {"xyz": [float(v) for v in s[2:5]], "aim": [float(v) for v in s[6:9]], "multihit": int(s[14])}
        stage["name"] = next(it)
        elements = []
        for _ in range(int(s[16])):
            tok = next(it).split("\t")
            assert len(tok) == 30, "the GUI reads 30 fields per element (strace 29)"
            elements.append(
                {
                    "origin": np.array([float(v) for v in tok[1:4]]),
                    "aim": np.array([float(v) for v in tok[4:7]]),
                    "zrot": float(tok[7]),
                    "aperture": tok[8],
                    "ap": tok[9:17],
                    "surface": tok[17],
                    "surf": [float(v) for v in tok[18:26]],
                    "file": tok[26],
                    "optic": tok[27],
                    "interaction": int(tok[28]),
                }
            )
        stage["elements"] = elements
        stages.append(stage)
    out["stages"] = stages
    trace = next(it).split("\t")
    assert trace[0] == "TRACE" and trace[1] == "NRAY"
    out["trace"] = {trace[k]: int(trace[k + 1]) for k in range(1, len(trace), 2)}
    return out


def read_csi(path):
    """Knots (x, z) and the end slopes of a .csi: N, N lines "x z", then "dz/dx_1 dz/dx_N"."""
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    n = int(rows[0][0])
    knots = np.array([[float(a), float(b)] for a, b in rows[1 : n + 1]])
    assert len(rows) == n + 2
    return knots[:, 0], knots[:, 1], float(rows[n + 1][0]), float(rows[n + 1][1])


def spline(x, z, s0, s1):
    """SolTrace's interpolant of a .csi: the cubic spline through the knots, clamped to the end
    slopes (Numerical Recipes' spline/splint) — here scipy's, an independent implementation."""
    return CubicSpline(x, z, bc_type=((1, s0), (1, s1)))


def surface_point(grid, y, z):
    """S = P + d n of the grid's interpolant, and dS/dy, written here from the definition."""
    d, d_y, _ = grid.evaluate(y, z)
    w = -y / (2 * F)
    s = np.sqrt(1 + w * w)
    n = np.stack([1 / s, w / s])
    P = np.stack([y * y / (4 * F), y])
    n_y = np.stack([-(y / (4 * F * F)) / s**3, -1 / (2 * F) / s**3])
    S = P + d * n
    S_y = np.stack([y / (2 * F), np.ones_like(y)]) + d_y * n + d * n_y
    return S, S_y  # rows: collector x, y


def wavy_grid(length=2.0, spacing=0.05):
    """A measured-like surface: 1.5 mm waviness of 1.2 m across, 1 mm of 0.8 m along, a 6 mm dent."""
    k, q = 2 * np.pi / 1.2, 2 * np.pi / 0.8

    def fn(Y, Z):
        dent = -6e-3 * np.exp(-((Y - 1.1) ** 2 + (Z - 0.3) ** 2) / (2 * 0.15**2))
        d = 1.5e-3 * np.sin(k * Y) + 1e-3 * np.cos(q * Z) * np.cos(0.5 * k * Y) + dent
        d_y = 1.5e-3 * k * np.cos(k * Y) - 0.5e-3 * k * np.cos(q * Z) * np.sin(0.5 * k * Y)
        d_y += dent * -(Y - 1.1) / 0.15**2
        d_z = -1e-3 * q * np.sin(q * Z) * np.cos(0.5 * k * Y) + dent * -(Z - 0.3) / 0.15**2
        return d, d_y, d_z

    return DeviationGrid.from_function(fn, focal_length=F, aperture=5.77, length=length, spacing=spacing, label="wavy")


# ---------------------------------------------------------------- tests
def test_design_trough_comes_back_as_the_parabola_strips_and_tube(tmp_path):
    grid = DeviationGrid.design(Collector(), spacing=0.25)
    system = setup(receiver=Receiver(diameter=0.07))
    out = write_soltrace(tmp_path / "design.stinput", grid, system, strip_width=0.5)
    st = read_stinput(out.stinput)
    mirror, receiver = st["stages"]
    assert mirror["multihit"] == 0 and receiver["multihit"] == 0
    assert len(mirror["elements"]) == 24 == len(out.surface_files)
    # strips tile z = −6…6 m: element origin (0, z_c, 0) aimed +Z, aperture 'l' of the strip's length
    zc = np.array([e["origin"][1] for e in mirror["elements"]])
    assert np.allclose(zc, np.arange(-5.75, 6.0, 0.5), atol=1e-12)
    for e in mirror["elements"]:
        assert e["origin"][0] == 0 and e["origin"][2] == 0
        assert np.allclose(e["aim"] - e["origin"], [0, 0, 1]) and e["zrot"] == 0
        assert e["aperture"] == "l" and float(e["ap"][2]) == pytest.approx(0.5)
        assert e["surface"] == "i" and e["optic"] == "troughscan mirror" and e["interaction"] == 2
        x, z, s0, s1 = read_csi(tmp_path / e["file"])
        # SolTrace refuses an aperture beyond the knots: the same digits at both ends
        assert e["ap"][0] == (tmp_path / e["file"]).read_text().splitlines()[1].split("\t")[0]
        assert float(e["ap"][1]) == x[-1]
        # A clamped cubic spline through a parabola's points with its end slopes is the parabola.
        xs = np.linspace(x[0], x[-1], 2001)
        sp = spline(x, z, s0, s1)
        assert np.abs(sp(xs) - xs**2 / (4 * F)).max() < 1e-12
        assert np.abs(sp(xs, 1) - xs / (2 * F)).max() < 1e-12
    # the tube: origin on its top (0, 0, f + R) aimed straight down, cylinder 1/R, the whole length
    (tube,) = receiver["elements"]
    assert np.allclose(tube["origin"], [0, 0, F + 0.035]) and np.allclose(tube["aim"] - tube["origin"], [0, 0, -1])
    assert tube["surface"] == "t" and tube["surf"][0] == pytest.approx(1 / 0.035)
    assert tube["aperture"] == "l" and [float(v) for v in tube["ap"][:3]] == [0, 0, pytest.approx(12.0)]
    assert tube["optic"] == "troughscan absorber" and tube["file"] == ""


def second_derivative_jump(grid, z):
    """Largest jump of ∂²d/∂y² of the grid's (C¹, bicubic Hermite) interpolant at its y nodes, at z."""
    y, eps = grid.y[1:-1], 1e-6
    zz = np.full_like(y, z)
    slopes = [grid.evaluate(y + k * eps, zz)[1] for k in (-2, -1, 1, 2)]
    return float(np.abs((slopes[3] - slopes[2]) / eps - (slopes[1] - slopes[0]) / eps).max())


def test_measured_surface_profiles_follow_the_grid_within_tolerance(tmp_path):
    # Tolerances: SolTrace's spline is C², the grid's interpolant only C¹ — its ∂²d/∂y² jumps by J at
    # the grid nodes — so the spline through knots h apart spreads each jump over about a knot
    # spacing: slope error ≈ 0.14 J h (measured on this surface at 1, 2, 4 and 8 knots per cell;
    # bounded here by J h/4), height error ≲ J h²/16; the smooth parts add (5/384) h⁴ max|d⁗| and
    # h³/24 max|d⁗| (≤ 1e-10 m, 1e-7 rad here). With 4 knots per 5 cm cell (h = 1.25 cm) and the
    # 6 mm dent (J ≈ 3e-3 /m), both are within the brief's 1e-5 m and 0.01 mrad.
    grid = wavy_grid()
    out = write_soltrace(tmp_path / "wavy.stinput", grid, setup(), strip_width=0.25, knots_per_cell=4)
    st = read_stinput(out.stinput)
    h = grid.spacing[0] / 4
    worst_h = worst_slope = 0.0
    for e, path in zip(st["stages"][0]["elements"], out.surface_files, strict=True):
        x, z, s0, s1 = read_csi(path)
        sp = spline(x, z, s0, s1)
        zc = e["origin"][1]
        y = np.linspace(grid.y[0], grid.y[-1], 16 * (grid.y.size - 1) + 1)[1:-1]  # between the knots too
        S, S_y = surface_point(grid, y, np.full_like(y, zc))
        J = second_derivative_jump(grid, zc)
        err_h = np.abs(sp(S[1]) - S[0]).max()
        err_slope = np.abs(np.arctan(sp(S[1], 1)) - np.arctan(S_y[0] / S_y[1])).max()
        assert err_h <= J * h * h / 16 + 1e-10
        assert err_slope <= J * h / 4 + 1e-7
        worst_h, worst_slope = max(worst_h, err_h), max(worst_slope, err_slope)
    assert worst_h < 1e-5
    assert worst_slope < 1e-5  # rad = 0.01 mrad
    # the profile really is the measured one, not the design: the dent's 6 mm shows
    _, z, _, _ = read_csi(out.surface_files[int(np.argmin(np.abs(out.strip_z - 0.3)))])
    x, _, _, _ = read_csi(out.surface_files[0])
    assert np.abs(z - x**2 / (4 * F)).max() > 4e-3


def test_sun_optics_and_trace_settings_are_written_explicitly(tmp_path):
    grid = wavy_grid(length=1.0, spacing=0.1)
    system = setup(
        sun=Sun.gaussian(2.9e-3),
        receiver=Receiver(diameter=0.09, point=(1.72, 0.004, 0.0), length=(-0.75, 0.75)),
        mirror=MirrorOptics(reflectivity=0.93, slope_error=2.5e-3, specularity_error=0.3e-3),
        incidence=0.1,
        tracking_error=2e-3,
        rays=12345,
        seed=7,
    )
    st = read_stinput(write_soltrace(tmp_path / "g.stinput", grid, system, strip_width=1.0).stinput)
    assert st["sun"]["shape"] == "g" and st["sun"]["sigma"] == pytest.approx(2.9)
    # the sun vector (cos θ cos τ, cos θ sin τ, sin θ) in SolTrace's (X, Y, Z) = (y, z, x)
    s = np.array([math.cos(0.1) * math.cos(2e-3), math.cos(0.1) * math.sin(2e-3), math.sin(0.1)])
    assert np.allclose(st["sun_xyz"] / np.linalg.norm(st["sun_xyz"]), [s[1], s[2], s[0]], atol=1e-12)
    front, back = st["optics"]["troughscan mirror"]
    assert front == {
        "dist": "g",
        "reflectivity": 0.93,
        "transmissivity": 0.0,
        "slope_mrad": pytest.approx(2.5),
        "spec_mrad": pytest.approx(0.3),
    }
    assert back["reflectivity"] == 0.0 and back["slope_mrad"] == pytest.approx(2.5)
    for face in st["optics"]["troughscan absorber"]:
        assert face["reflectivity"] == 0.0 and face["transmissivity"] == 0.0
    (tube,) = st["stages"][1]["elements"]
    assert np.allclose(tube["origin"], [0.004, 0.0, 1.72 + 0.045]) and tube["surf"][0] == pytest.approx(1 / 0.045)
    assert float(tube["ap"][2]) == pytest.approx(1.5)
    assert st["trace"]["NRAY"] == 12345 and st["trace"]["SEED"] == 7
    assert st["trace"]["SUNSHAPE"] == 1 and st["trace"]["ERRORS"] == 1


@pytest.mark.parametrize(("sun", "shape"), [(Sun.pillbox(4.0e-3), "p"), (Sun.buie(0.05), "d")])
def test_pillbox_half_width_and_buie_table(tmp_path, sun, shape):
    grid = wavy_grid(length=1.0, spacing=0.1)
    system = setup(sun=sun)
    st = read_stinput(write_soltrace(tmp_path / "s.stinput", grid, system, strip_width=1.0).stinput)
    assert st["sun"]["shape"] == shape
    if sun.shape == "pillbox":
        assert st["sun"]["halfwidth"] == pytest.approx(4.0) and st["sun"]["user"].size == 0
    else:
        theta, radiance = st["sun"]["user"].T
        # SolTrace needs > 2 points from 0 up; relative radiance, 1 at the centre
        assert theta[0] == 0 and (np.diff(theta) > 0).all() and theta[-1] == pytest.approx(43.6)
        assert np.allclose(radiance, buie_radiance(theta * 1e-3, 0.05), rtol=1e-12)
        assert radiance[0] == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sun": "pillbox"},  # a troughscan.optics.Sun, not its name
        {"receiver": 0.07},
        {"receiver": Receiver(direction=(0.0, 1.0, 0.0))},  # the exports place the tube along z
        {"mirror": 0.95},
        {"rays": 0},
        {"seed": -1},
        {"seed": 2**31},
        {"incidence": 2.0},
        {"rays": 1.5e6},
    ],
)
def test_a_bad_optical_setup_is_an_input_error(tmp_path, kwargs):
    with pytest.raises(InputError):
        write_soltrace(tmp_path / "x.stinput", wavy_grid(length=1.0, spacing=0.1), setup(**kwargs))


def test_bad_export_arguments_are_input_errors(tmp_path):
    grid = wavy_grid(length=1.0, spacing=0.1)
    with pytest.raises(InputError, match="stinput"):
        write_soltrace(tmp_path / "x.txt", grid, setup())
    with pytest.raises(InputError, match="DeviationGrid"):
        write_soltrace(tmp_path / "x.stinput", np.zeros((3, 3)), setup())
    with pytest.raises(InputError, match="strip_width"):
        write_soltrace(tmp_path / "x.stinput", grid, setup(), strip_width=0)
    with pytest.raises(InputError, match="knots_per_cell"):
        write_soltrace(tmp_path / "x.stinput", grid, setup(), knots_per_cell=0)
    with pytest.raises(InputError, match="setup"):
        write_soltrace(tmp_path / "x.stinput", grid, {"sun": "pillbox"})
    with pytest.raises(InputError, match="shade"):
        write_soltrace(tmp_path / "x.stinput", grid, setup(receiver=Receiver(shading_diameter=0.125)))
    assert not list(tmp_path.iterdir())


def test_outputs_are_atomic_and_never_over_an_input(tmp_path):
    grid = wavy_grid(length=1.0, spacing=0.1)
    target = tmp_path / "w.stinput"
    target.write_text("an input the caller read\n")
    with pytest.raises(InputError, match="input"):
        write_soltrace(target, grid, setup(), inputs=[target])
    assert target.read_text() == "an input the caller read\n"
    csi = tmp_path / "w_strip000.csi"
    csi.write_text("also an input\n")
    with pytest.raises(InputError, match="input"):
        write_soltrace(target, grid, setup(), strip_width=1.0, inputs=[csi])
    assert csi.read_text() == "also an input\n" and target.read_text() == "an input the caller read\n"
    out = write_soltrace(target, grid, setup(), strip_width=1.0)
    assert read_stinput(out.stinput)["stages"][0]["elements"][0]["file"] == "w_strip000.csi"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary files left
