"""The commands write run folders: manifests, results flowing between stages, the issue's
overwrite cases, killed runs and one-line errors (on the session's small simulated campaign)."""

import errno
import hashlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from troughscan.cli import main
from troughscan.defaults import MEASUREMENT_SIGMA_MM
from troughscan.focus.strips import strip_focus
from troughscan.io.inspection_files import read_best_fit_pose
from troughscan.io.ply import write_points_ply
from troughscan.io.run_folder import RunFolder, read_manifest, verify_outputs
from troughscan.io.scans import read_points

STRIPS = "1,-1"  # two of the paper's eight strips: enough for every check, a fraction of the time


def run_cli(*args) -> int:
    """``troughscan ARGS`` in this process; the exit status."""
    return main([str(a) for a in args])


def _sha(path):
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def _one_error_line(capsys, command):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"troughscan {command}: error: "), err
    return err[0]


@pytest.fixture(scope="module")
def small_register_dir(register_dir, tmp_path_factory):
    """A register run folder holding every 10th point of the session's merged cloud (a fast cloud)."""
    out = tmp_path_factory.mktemp("small") / "reg"
    pts, props = read_points(register_dir / "merged.ply")
    doc = json.loads((register_dir / "registration.json").read_text())
    with RunFolder(out, command="register", inputs=[register_dir / "merged.ply"]) as run:
        write_points_ply(run.path / "merged.ply", pts[::10], {"scan": props["scan"][::10]})
        shutil.copy(register_dir / "registration.json", run.path / "registration.json")
        run.results["uncertainty_mm"] = doc["uncertainty_mm"]
    return out


@pytest.fixture(autouse=True)
def no_focus_figures(monkeypatch):
    """Figs. 14/15 are the figures' tests' business; here they would be most of the time."""
    import troughscan.focus.figures as figures

    monkeypatch.setattr(figures, "save_focus_figures", lambda table, out_dir, name=None: {})


@pytest.fixture
def maps_uncertainty(monkeypatch):
    """The 1σ uncertainty the 3σ map was drawn with (the PNGs themselves skipped)."""
    seen = []
    import troughscan.inspection.maps as maps

    monkeypatch.setattr(maps, "save_deviation_maps", lambda *a, uncertainty_mm, **k: seen.append(uncertainty_mm) or [])
    return seen


def test_register_records_its_inputs_outputs_and_uncertainty(register_dir, campaign_dir):
    doc = verify_outputs(register_dir)
    assert doc["command"] == "register" and doc["options"]["reference_scan"] == 1
    assert {o["path"] for o in doc["outputs"]} == {"merged.ply", "registration.json", "residual_histograms.png"}
    files = ["campaign.json"] + [f"scan_{k:02d}.ply" for k in range(1, 5)]
    assert [(pathlib.Path(i["path"]).name, i["sha256"]) for i in doc["inputs"]] == [
        (f, _sha(campaign_dir / f)) for f in files
    ]
    reg = json.loads((register_dir / "registration.json").read_text())
    assert doc["results"]["uncertainty_mm"] == reg["uncertainty_mm"]
    # The a-posteriori uncertainty is the largest per-scan residual σ of the registration.
    assert reg["uncertainty_mm"] == pytest.approx(max(s["residual_sigma_mm"] for s in reg["scans"]))


def test_inspect_takes_the_uncertainty_from_the_register_folder(inspect_dir, register_dir):
    doc = verify_outputs(inspect_dir)
    reg = read_manifest(register_dir)
    assert doc["results"]["uncertainty_mm"] == reg["results"]["uncertainty_mm"]
    assert str(register_dir / "manifest.json") in doc["results"]["uncertainty_source"]
    assert str(register_dir / "manifest.json") in [i["path"] for i in doc["inputs"]]
    ins = json.loads((inspect_dir / "inspection.json").read_text())
    assert doc["results"]["mean_deviation_mm"] == ins["mean_mm"]
    assert doc["results"]["alignment_displacement_m"] == pytest.approx(ins["mean_mm"] * 1e-3, rel=1e-15)
    # Against the simulation: the reference is the loaded structure itself, so what is left after
    # the rigid fit is noise (σ ≈ 3.6 mm over ~1.9e5 points: ±0.01 mm) plus the part of the as-built
    # shape the fit absorbs (−0.13 mm on the demo): well within 0.5 mm.
    assert abs(ins["mean_mm"]) < 0.5


def test_the_uncertainty_reaching_the_3sigma_map(small_register_dir, campaign_dir, maps_uncertainty, tmp_path, capsys):
    expected = read_manifest(small_register_dir)["results"]["uncertainty_mm"]
    reference = campaign_dir / "reference.ply"
    cloud = small_register_dir / "merged.ply"
    # From the manifest, into a subfolder of the input's folder (which is allowed).
    assert run_cli("inspect", cloud, "--reference", reference, "--out", small_register_dir / "insp") == 0
    assert "the registration's, from" in capsys.readouterr().out
    # Given on the command line, with a unit.
    assert run_cli("inspect", cloud, "--reference", reference, "--out", tmp_path / "a", "--uncertainty-mm", "2.5mm",
                   "--quiet") == 0  # fmt: skip
    # From registration.json in a folder written before manifests.
    plain = tmp_path / "plain"
    plain.mkdir()
    shutil.copy(cloud, plain / "merged.ply")
    shutil.copy(small_register_dir / "registration.json", plain / "registration.json")
    assert run_cli("inspect", plain / "merged.ply", "--reference", reference, "--out", tmp_path / "b", "--quiet") == 0
    # Neither: the paper's bound.
    (plain / "registration.json").unlink()
    assert run_cli("inspect", plain / "merged.ply", "--reference", reference, "--out", tmp_path / "c", "--quiet") == 0
    assert maps_uncertainty == [expected, 2.5, expected, MEASUREMENT_SIGMA_MM]
    assert read_manifest(tmp_path / "c")["results"]["uncertainty_source"].startswith("the default")


def test_focus_takes_the_alignment_displacement_with_the_demos_sign(inspect_dir, tmp_path):
    mean_mm = json.loads((inspect_dir / "inspection.json").read_text())["mean_mm"]
    assert run_cli("focus", inspect_dir / "aligned.ply", "--out", tmp_path / "f", "--z", STRIPS, "--quiet") == 0
    assert run_cli("focus", inspect_dir / "aligned.ply", "--out", tmp_path / "f0", "--z", STRIPS,
                   "--alignment-displacement", "0mm", "--quiet") == 0  # fmt: skip
    doc = verify_outputs(tmp_path / "f")
    assert doc["results"]["alignment_displacement_m"] == pytest.approx(mean_mm * 1e-3, rel=1e-15)
    dx = [s["delta_x_mm"] for s in json.loads((tmp_path / "f" / "focus.json").read_text())["strips"]]
    dx0 = [s["delta_x_mm"] for s in json.loads((tmp_path / "f0" / "focus.json").read_text())["strips"]]
    # The mean deviation is subtracted from the focus (paper §4.1.2: 0.197 mm of Table 5).
    np.testing.assert_allclose(dx, np.array(dx0) - mean_mm, atol=1e-9)
    # The demo's own convention (report/study.py): alignment_displacement = mean_mm · 1e-3 and the
    # best-fit as the alignment of Δx's budget (here read back from inspection.json).
    pts, props = read_points(inspect_dir / "aligned.ply")
    pose = read_best_fit_pose(inspect_dir / "inspection.json")
    demo = strip_focus(
        pts, z=(1.0, -1.0), alignment_displacement=float(mean_mm) * 1e-3, alignment=pose, parts=props.get("part")
    )
    np.testing.assert_allclose(dx, [s.delta_x_mm for s in demo], atol=1e-9)
    assert doc["results"]["delta_x_mm"] == pytest.approx(dx, abs=1e-12)
    total = doc["results"]["delta_x_sigma_total_mm"]
    assert np.all(np.isfinite(total)) and total == pytest.approx([s.delta_x_sigma_total_mm for s in demo], abs=1e-9)
    assert doc["results"]["alignment_budget_from"] == str(inspect_dir / "inspection.json")


# --- the overwrite cases: each refused before any work, the input untouched -------------


def test_focus_input_named_focus_csv(inspect_dir, tmp_path, capsys):
    pts, _ = read_points(inspect_dir / "aligned.ply")
    d = tmp_path / "d"
    d.mkdir()
    np.savetxt(d / "focus.csv", pts[::50], delimiter=",")
    before = _sha(d / "focus.csv")
    assert run_cli("focus", d / "focus.csv", "--out", d, "--z", STRIPS) == 2
    assert "holds the input" in _one_error_line(capsys, "focus")
    assert _sha(d / "focus.csv") == before and sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_report_out_naming_the_registration_json(register_dir, tmp_path, capsys):
    before = _sha(register_dir / "registration.json")
    assert run_cli("report", "--out", register_dir / "registration.json", "--registration", register_dir) == 2
    assert "file of the input folder" in _one_error_line(capsys, "report")
    assert run_cli("report", "--out", register_dir / "report.html", "--registration", register_dir) == 2
    assert "inside the run folder" in _one_error_line(capsys, "report")
    assert _sha(register_dir / "registration.json") == before
    verify_outputs(register_dir)


def test_register_campaign_named_registration_json(campaign_dir, tmp_path, capsys):
    doc = json.loads((campaign_dir / "campaign.json").read_text())
    for e in doc["scans"]:
        e["file"] = str(campaign_dir / e["file"])
    d = tmp_path / "site"
    d.mkdir()
    (d / "registration.json").write_text(json.dumps(doc))
    before = _sha(d / "registration.json")
    assert run_cli("register", d / "registration.json", "--out", d, "--overwrite") == 2
    assert "holds the input" in _one_error_line(capsys, "register")
    assert _sha(d / "registration.json") == before and [p.name for p in d.iterdir()] == ["registration.json"]


def test_inspect_init_file_in_the_output_folder(inspect_dir, register_dir, campaign_dir, capsys):
    before = verify_outputs(inspect_dir)
    rc = run_cli("inspect", register_dir / "merged.ply", "--reference", campaign_dir / "reference.ply",
                 "--init", inspect_dir / "inspection.json", "--out", inspect_dir, "--overwrite")  # fmt: skip
    assert rc == 2 and "holds the input" in _one_error_line(capsys, "inspect")
    assert verify_outputs(inspect_dir) == before


def test_inspect_into_its_own_inputs_folder(register_dir, campaign_dir, capsys):
    before = verify_outputs(register_dir)
    rc = run_cli("inspect", register_dir / "merged.ply", "--reference", campaign_dir / "reference.ply",
                 "--out", register_dir, "--overwrite")  # fmt: skip
    assert rc == 2 and "holds the input" in _one_error_line(capsys, "inspect")
    assert verify_outputs(register_dir) == before


# --- second runs, concurrent runs, killed runs ---------------------------------------------------


def test_a_second_run_is_refused_then_replaces_with_overwrite(inspect_dir, tmp_path, capsys):
    cloud = tmp_path / "aligned.ply"  # alone: no inspection beside it, so no Δx budget (NaN → null)
    shutil.copy(inspect_dir / "aligned.ply", cloud)
    out = tmp_path / "f"
    args = ("focus", cloud, "--out", out, "--z", STRIPS, "--quiet", "--alignment-displacement", "0")
    assert run_cli(*args, "--width", "5cm") == 0
    first = verify_outputs(out)
    assert first["results"]["delta_x_sigma_total_mm"] == [None, None]
    assert first["results"]["alignment_budget_from"] is None
    assert run_cli(*args, "--width", "4cm") == 2
    assert "earlier `troughscan focus` run" in _one_error_line(capsys, "focus")
    assert verify_outputs(out) == first
    assert run_cli(*args, "--width", "4cm", "--overwrite") == 0
    assert verify_outputs(out)["options"]["width"] == pytest.approx(0.04)
    with RunFolder(out, command="focus", overwrite=True):  # another run holds the folder
        assert run_cli(*args, "--overwrite") == 2
    assert "another troughscan run" in _one_error_line(capsys, "focus")


def test_a_killed_run_leaves_the_old_folder_whole(inspect_dir, tmp_path):
    cloud = inspect_dir / "aligned.ply"
    out = tmp_path / "f"
    args = ["focus", str(cloud), "--out", str(out), "--z", STRIPS, "--quiet", "--alignment-displacement", "0"]
    assert run_cli(*args) == 0
    old = verify_outputs(out)
    # SIGKILL at the worst point: every new file written into the .partial folder, no manifest yet.
    code = textwrap.dedent(
        f"""
        import os, signal
        import troughscan.focus.figures as figures
        import troughscan.io.run_folder as rf
        from troughscan.cli import main
        figures.save_focus_figures = lambda table, out_dir, name=None: {{}}
        rf._write_manifest = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
        main({[*args, "--overwrite", "--width", "4cm"]!r})
        """
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == -signal.SIGKILL, r.stderr
    (partial,) = tmp_path.glob(".f.partial-*")
    assert {"focus.json", "focus.csv"} <= {p.name for p in partial.iterdir()}
    assert not (partial / "manifest.json").exists()
    assert verify_outputs(out) == old  # not a mix: the old run, whole, under its own manifest
    assert run_cli(*args, "--overwrite", "--width", "4cm") == 0
    assert not list(tmp_path.glob(".f.*")) and verify_outputs(out)["options"]["width"] == pytest.approx(0.04)


# --- one line for every error --------------------------------------------------------------------


def test_a_full_disk_is_one_line_and_leaves_nothing(inspect_dir, tmp_path, monkeypatch, capsys):
    import troughscan.focus.table as table

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(table, "write_text_atomic", full)
    out = tmp_path / "f"
    rc = run_cli(
        "focus", inspect_dir / "aligned.ply", "--out", out, "--z", STRIPS, "--alignment-displacement", "0", "--quiet"
    )
    line = _one_error_line(capsys, "focus")
    assert rc == 2 and line == f"troughscan focus: error: No space left on device ({out / 'focus.json'})"
    assert not any(tmp_path.iterdir())


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a 0o500 folder")
def test_a_read_only_folder_is_one_line(small_register_dir, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert run_cli("focus", small_register_dir / "merged.ply", "--out", ro / "f") == 2
    finally:
        ro.chmod(0o700)
    assert "Permission denied" in _one_error_line(capsys, "focus")


def test_a_folder_refusing_writes_is_one_line_before_any_work(small_register_dir, tmp_path, monkeypatch, capsys):
    # As root a chmod 0o500 folder is writable: the kernel's refusal is simulated at mkdir.
    ro = tmp_path / "ro"
    real_mkdir = pathlib.Path.mkdir

    def mkdir(self, *a, **k):
        if ro in (self, *self.parents):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
        return real_mkdir(self, *a, **k)

    monkeypatch.setattr(pathlib.Path, "mkdir", mkdir)
    import troughscan.cli.focus as focus_cli

    monkeypatch.setattr(focus_cli, "strip_focus", lambda *a, **k: pytest.fail("work started"))
    assert run_cli("focus", small_register_dir / "merged.ply", "--out", ro / "f", "--alignment-displacement", "0") == 2
    assert _one_error_line(capsys, "focus") == f"troughscan focus: error: Permission denied ({ro})"


def test_a_bad_file_an_existing_file_as_out_and_debug(tmp_path, capsys):
    bad = tmp_path / "cut.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty double x\n")
    assert run_cli("focus", bad, "--out", tmp_path / "f") == 2
    assert str(bad) in _one_error_line(capsys, "focus")
    assert not (tmp_path / "f").exists()
    assert run_cli("focus", bad, "--out", bad) == 2
    line = _one_error_line(capsys, "focus")
    assert "is an existing file, not a folder" in line and line.endswith("(--out)")
    assert run_cli("--debug", "focus", bad, "--out", tmp_path / "f") == 2
    err = capsys.readouterr().err
    assert err.startswith("Traceback") and err.strip().splitlines()[-1].startswith("troughscan focus: error: ")
    assert run_cli("focus", bad, "--out", tmp_path / "f", "--debug") == 2
    assert "Traceback" in capsys.readouterr().err


def test_ctrl_c_exits_130_and_leaves_nothing(inspect_dir, tmp_path, monkeypatch, capsys):
    import troughscan.cli.focus as focus_cli

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(focus_cli, "strip_focus", interrupted)
    assert (
        run_cli(
            "focus", inspect_dir / "aligned.ply", "--out", tmp_path / "f", "--quiet", "--alignment-displacement", "0"
        )
        == 130
    )
    assert capsys.readouterr().err.strip() == "troughscan focus: interrupted"
    assert not any(tmp_path.iterdir())
