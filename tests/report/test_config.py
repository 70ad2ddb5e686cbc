"""The study configuration (TOML): round trip, bad files, subcommands taking their defaults."""

import json
import subprocess
import sys

import numpy as np
import pytest

import troughscan as ts
from troughscan.io.ply import write_points_ply
from troughscan.report.config import StudyConfig


def test_round_trip(tmp_path):
    cfg = StudyConfig(
        seed=3,
        load_cases=("torsion",),
        scanner={"resolution": 16},
        focus={"z": [1.0, -1.0], "width": 0.1},
        as_built={"torsion_stiffness_ratio": 0.9},
    )
    cfg.save(tmp_path / "c.toml")
    back = StudyConfig.load(tmp_path / "c.toml")
    assert back.to_dict() == cfg.to_dict()


@pytest.mark.parametrize(
    "text,match",
    [
        ("seed = ", "TOML"),
        ("colour = 3", "unknown keys"),
        ("load_cases = ['wind']", "load case"),
        ("focus = 3", "table"),
    ],
)
def test_bad_config_files(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ts.FileFormatError, match=match):
        StudyConfig.load(p)
    with pytest.raises(ts.FileFormatError, match="does not exist"):
        StudyConfig.load(tmp_path / "missing.toml")


def _strip_cloud(path, f=1.715):
    rng = np.random.default_rng(0)
    y = rng.uniform(-2.8, 2.8, 40000)
    z = rng.choice([-1.0, 1.0], 40000) + rng.uniform(-0.05, 0.05, 40000)
    write_points_ply(path, np.column_stack([y * y / (4 * f), y, z]))


def test_subcommand_takes_defaults_from_config(tmp_path):
    _strip_cloud(tmp_path / "cloud.ply")
    (tmp_path / "c.toml").write_text("[focus]\nz = [1.0, -1.0]\nwidth = 0.02\nrear_offset = 0.0\n")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "troughscan.cli",
            "focus",
            str(tmp_path / "cloud.ply"),
            "--out",
            str(tmp_path / "f"),
            "--config",
            str(tmp_path / "c.toml"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "f" / "focus.json").read_text())
    assert [s["z_m"] for s in doc["strips"]] == [1.0, -1.0]
    # rear_offset = 0 from the config: the fit reads the true focal length of this surface.
    assert doc["strips"][0]["focal_length_mm"] == pytest.approx(1715.0, abs=0.05)
    # An option given on the command line wins over the config.
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "troughscan.cli",
            "focus",
            str(tmp_path / "cloud.ply"),
            "--out",
            str(tmp_path / "g"),
            "--config",
            str(tmp_path / "c.toml"),
            "--z",
            "1.0",
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert [s["z_m"] for s in json.loads((tmp_path / "g" / "focus.json").read_text())["strips"]] == [1.0]
    (tmp_path / "typo.toml").write_text("[focus]\nwidht = 0.02\n")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "troughscan.cli",
            "focus",
            str(tmp_path / "cloud.ply"),
            "--out",
            str(tmp_path / "h"),
            "--config",
            str(tmp_path / "typo.toml"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "widht" in r.stderr
