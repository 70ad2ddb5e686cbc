"""``troughscan export``: a surface file to SolTrace or Tonatiuh++ from the command line, its options
written into the files, and its refusals as one-line errors."""

import numpy as np
import pytest

from troughscan.cli import main
from troughscan.surface.grid import DeviationGrid


@pytest.fixture
def grid_file(tmp_path):
    k = 2 * np.pi / 1.5

    def fn(Y, Z):
        return 2e-3 * np.sin(k * Y), 2e-3 * k * np.cos(k * Y), np.zeros_like(Y)

    grid = DeviationGrid.from_function(fn, focal_length=1.71, aperture=5.77, length=2.0, spacing=0.1, label="wavy")
    path = tmp_path / "wavy.npz"
    grid.save(path)
    return path


def _fields(text, head):
    (line,) = [ln for ln in text.splitlines() if ln.startswith(head)]
    return line.split("\t")


def test_export_to_soltrace_writes_the_options_into_the_system(tmp_path, grid_file, capsys):
    out = tmp_path / "st" / "wavy.stinput"
    argv = ["export", str(grid_file), "--soltrace", str(out), "--receiver-diameter", "80mm", "--slope-error", "2.5"]
    argv += ["--sun", "gaussian", "--sigma", "2.9mrad", "--rays", "2e5", "--seed", "5", "--strip-width", "50cm"]
    assert main(argv) == 0
    assert "4 strips" in capsys.readouterr().out
    text = out.read_text()
    assert sorted(p.name for p in out.parent.iterdir()) == ["wavy.stinput"] + [f"wavy_strip00{k}.csi" for k in range(4)]
    sun = _fields(text, "SUN\t")
    assert sun[4] == "g" and float(sun[6]) == pytest.approx(2.9)
    mirror = [ln.split("\t") for ln in text.splitlines() if ln.startswith("OPTICAL.v2")][0]
    assert float(mirror[5]) == 1.0 and float(mirror[7]) == pytest.approx(2.5)  # reflectivity, slope error (mrad)
    trace = _fields(text, "TRACE\t")
    assert trace[2] == "200000" and trace[8] == "5"
    tube = [ln.split("\t") for ln in text.splitlines() if ln.endswith("m") and "\tt\t" in ln][0]
    assert float(tube[18]) == pytest.approx(1 / 0.04)


def test_export_to_tonatiuh_writes_scene_mesh_and_script(tmp_path, grid_file):
    out = tmp_path / "wavy.tnhpp"
    assert main(["export", str(grid_file), "--tonatiuh", str(out), "--sun", "buie", "--csr", "0.05", "--quiet"]) == 0
    assert out.read_text().startswith("#Inventor V2.1 ascii")
    assert "SunBuie" in out.read_text() and (tmp_path / "wavy.obj").exists() and (tmp_path / "wavy.tnhpps").exists()


def test_export_refusals_are_one_line_errors(tmp_path, grid_file, capsys):
    # an output that would replace the input: a grid saved as scene.obj, exported as scene.tnhpp
    disguised = tmp_path / "scene.obj"
    disguised.write_bytes(grid_file.read_bytes())
    assert main(["export", str(disguised), "--tonatiuh", str(tmp_path / "scene.tnhpp"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("troughscan export: error:") and "input" in err and len(err.splitlines()) == 1
    assert disguised.read_bytes() == grid_file.read_bytes()
    # no surface there
    assert main(["export", str(tmp_path / "none.npz"), "--soltrace", str(tmp_path / "x.stinput")]) == 2
    assert "no such surface file" in capsys.readouterr().err
    # a wrong suffix
    assert main(["export", str(grid_file), "--soltrace", str(tmp_path / "x.txt")]) == 2
    assert ".stinput" in capsys.readouterr().err
    # an implausible slope error (mrad) and both targets: argparse's own refusals
    for argv in (
        ["--soltrace", str(tmp_path / "x.stinput"), "--slope-error", "60"],
        ["--soltrace", str(tmp_path / "x.stinput"), "--tonatiuh", str(tmp_path / "x.tnhpp")],
    ):
        with pytest.raises(SystemExit) as exc:
            main(["export", str(grid_file), *argv])
        assert exc.value.code == 2
    assert not list(tmp_path.glob("x.*"))


def test_export_of_a_surface_model_folder_is_its_mean_grid(tmp_path):
    import importlib.util
    from pathlib import Path

    import troughscan as ts
    from troughscan.io.soltrace import write_soltrace
    from troughscan.optics import MirrorOptics, OpticalSetup, Receiver, Sun

    spec = importlib.util.spec_from_file_location("synth", Path(__file__).parents[1] / "surface" / "synth.py")
    synth = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(synth)
    k = 2 * np.pi / 1.5

    def field(Y, Z):
        return 2e-3 * np.sin(k * Y), 2e-3 * k * np.cos(k * Y), np.zeros_like(Y)

    points, _ = synth.rear_cloud(synth.SHORT, field, seed=11, density=4000, sigma=0.0015)
    model = ts.fit_surface(points, synth.SHORT)
    folder = tmp_path / "surface"
    folder.mkdir()
    model.save(folder / "surface_model.npz")
    out = tmp_path / "cli" / "m.stinput"
    assert main(["export", str(folder), "--soltrace", str(out), "--spacing", "10cm", "--quiet"]) == 0
    # the same file as the library writes for the model's mean grid at that spacing
    grid = model.grid(spacing=0.1)
    setup = OpticalSetup(
        Sun.pillbox(), Receiver(point=(grid.focal_length, 0.0, 0.0)), MirrorOptics(), 0.0, 0.0, 10**6, 0
    )
    expected = write_soltrace(tmp_path / "lib" / "m.stinput", grid, setup)
    assert out.read_text() == expected.stinput.read_text()
    for a, b in zip(sorted(out.parent.glob("*.csi")), expected.surface_files, strict=True):
        assert a.read_text() == b.read_text()
