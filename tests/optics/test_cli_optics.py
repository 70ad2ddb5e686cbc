"""``troughscan optics``: a DeviationGrid file traced into a run folder (optics.json, figures,
manifest), its numbers those of the API with the same arguments, and refused input as one line."""

import json

import numpy as np
import pytest

import troughscan as ts
from troughscan.cli import main
from troughscan.io.run_folder import read_manifest
from troughscan.surface import DeviationGrid


@pytest.fixture(scope="module")
def wavy_npz(tmp_path_factory):
    A, k = 0.4e-3, 2 * np.pi / 0.5
    grid = DeviationGrid.from_function(
        lambda Y, Z: (A * np.sin(k * Y), A * k * np.cos(k * Y), np.zeros_like(Y)),
        focal_length=1.71,
        aperture=5.77,
        length=12.0,
        spacing=0.05,
        label="wavy",
    )
    path = tmp_path_factory.mktemp("optics") / "wavy.npz"
    grid.save(path)
    return path, grid


def test_optics_writes_its_folder_with_the_apis_numbers(wavy_npz, tmp_path, capsys):
    path, grid = wavy_npz
    out = tmp_path / "optics"
    argv = ["optics", str(path), "--out", str(out), "--rays", "1e5", "--seed", "4", "--slope-error", "1mrad"]
    assert main(argv + ["--no-curves"]) == 0
    doc = json.loads((out / "optics.json").read_text())
    api = ts.intercept_factor(grid, rays=100_000, seed=4, slope_error=1e-3, curves=False)
    # Same rays, same surface: the same counts exactly.
    assert doc["hits"] == api.tally.hits and doc["rays"] == api.tally.on_mirror
    assert doc["intercept_factor"] == pytest.approx(api.gamma, abs=0)
    assert doc["intercept_factor_design"] == pytest.approx(api.gamma_design, abs=0)
    assert doc["slope_error_mrad"] == pytest.approx(1.0)
    for name in ("optics_flux.png", "optics_fdx.png", "optics_strips.png", "optics_acceptance.png"):
        assert (out / name).stat().st_size > 1000
    # the traced surface and system exported beside the results, as `troughscan export` writes them
    assert (out / "wavy.stinput").read_text().startswith("# SOLTRACE VERSION")
    assert any(out.glob("wavy_strip*.csi")) and (out / "wavy.obj").is_file()
    assert 'file "wavy.obj"' in (out / "wavy.tnhpp").read_text()
    manifest = read_manifest(out)
    assert manifest["results"]["intercept_factor"] == doc["intercept_factor"]
    assert "intercept factor" in capsys.readouterr().out
    # A second run into the same folder is refused, then replaces it with --overwrite.
    assert main(argv + ["--no-curves", "--quiet"]) == 2
    assert main(argv + ["--no-curves", "--quiet", "--overwrite", "--sun", "buie", "--csr", "0.2"]) == 0
    assert json.loads((out / "optics.json").read_text())["sun"] == {"shape": "buie", "csr": 0.2}


def test_refused_input_is_one_line(wavy_npz, tmp_path, capsys):
    path, _ = wavy_npz
    with pytest.raises(SystemExit):
        main(["optics", str(path), "--out", str(tmp_path / "a"), "--receiver-diameter", "70"])  # 70 m
    capsys.readouterr()
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    assert main(["optics", str(bad), "--out", str(tmp_path / "b"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("troughscan optics: error: ")
