"""Bad files give one FileFormatError naming the file (and the line or the key), never another
exception: OBJ/OFF meshes, campaign JSON, registration JSON; writers refuse what readers would."""

from __future__ import annotations

import json

import numpy as np
import pytest

from troughscan import FileFormatError, InputError, Scan
from troughscan.io import read_mesh, read_scans, write_scans
from troughscan.io.campaign_files import load_campaign
from troughscan.io.registration_files import read_registration_json

TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


@pytest.mark.parametrize(
    "text,match",
    [
        (TRIANGLE + "f 0 1 2\n", r"line 4: face vertex index 0"),  # used to wrap to the last vertex
        (TRIANGLE + "f 1 2 4\n", r"line 4: face refers to vertex 4, the file has 3"),
        (TRIANGLE + "f 1 2 -4\n", r"line 4: relative index -4"),
        (TRIANGLE + "f 1 2", r"line 4: a face needs at least 3 vertices"),  # cut mid-line
        ("v 0 0 0\nv 1 0 0\nv 0 1", r"line 3: a vertex needs x y z"),  # cut mid-line
        (TRIANGLE + "f 1 2 x\n", r"line 4: face vertex 'x' is not an index"),
        ("v 0 0 nan\n" + TRIANGLE[8:] + "v 0 0 1\nf 1 2 3\n", r"line 1: vertex coordinates are not finite"),
        (TRIANGLE, r"no faces"),
    ],
)
def test_bad_obj_names_the_line(tmp_path, text, match):
    (tmp_path / "m.obj").write_text(text)
    with pytest.raises(FileFormatError, match=match) as err:
        read_mesh(tmp_path / "m.obj")
    assert err.value.path == str(tmp_path / "m.obj")


def test_obj_relative_indices_texture_normals_and_polygons(tmp_path):
    (tmp_path / "m.obj").write_text(
        "# quad and triangle\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\n"
        "v 2 2 0\nf -1 -3 -4\n"
    )
    m = read_mesh(tmp_path / "m.obj")
    # triangles first, then the quad split along its diagonal 0–2; -1 -3 -4 after 5 vertices is 4 2 1
    assert m.triangles.tolist() == [[4, 2, 1], [0, 1, 2], [0, 2, 3]]
    assert np.array_equal(m.vertices[4], [2.0, 2.0, 0.0])


OFF_HEAD = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n"


@pytest.mark.parametrize(
    "text,match",
    [
        (OFF_HEAD + "3 0 1 3\n", r"line 6: vertex index '3' outside \[0, 2\]"),
        (OFF_HEAD + "3 0 1", r"line 6: face announces 3 vertices but lists 2"),  # cut mid-line
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n", r"announces 3 vertices and 1 faces but 2 lines follow"),  # cut short
        ("OFF\n3 x 0\n", r"line 2: expected the counts"),
        (OFF_HEAD + "2 0 1\n", r"line 6: expected a vertex count ≥ 3"),
        ("PLY\n", r"line 1: not an OFF file"),
        ("OFF\n3 1 0\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n", r"line 4: vertex coordinates are not numbers"),
    ],
)
def test_bad_off_names_the_line(tmp_path, text, match):
    (tmp_path / "m.off").write_text(text)
    with pytest.raises(FileFormatError, match=match):
        read_mesh(tmp_path / "m.off")


@pytest.fixture
def scan_file(tmp_path):
    write_scans(tmp_path / "s.ply", Scan(np.arange(9.0).reshape(3, 3) + 10.0))
    return "s.ply"


I4 = np.eye(4).tolist()


@pytest.mark.parametrize(
    "doc,match",
    [
        ([1, 2], r"expected an object"),
        ({"scans": {}}, r"scans: expected a non-empty list"),
        ({"scans": []}, r"scans: expected a non-empty list"),
        ({"scans": [3]}, r"scans\[0\]: expected an object"),
        ({"scans": [{"T_world_scan_approx": I4}]}, r"scans\[0\]\.file: expected a file name"),
        ({"scans": [{"file": 3, "T_world_scan_approx": I4}]}, r"scans\[0\]\.file: expected a file name"),
        ({"scans": [{"file": "s.ply"}]}, r"scans\[0\] lacks 'T_world_scan_approx'"),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": [["a"] * 4] * 4}]}, r"approx: expected a 4x4"),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": [[1, 2], [3]]}]}, r"approx: expected a 4x4"),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": [[True] * 4] * 4}]}, r"expected a 4x4 matrix of numbers"),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": (2 * np.eye(4)).tolist()}]}, r"last row"),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": np.diag([2, 1, 1, 1.0]).tolist()}]}, r"not a rotation"),
        ({"scans": [{"file": "s.ply", "scan_index": "0", "T_world_scan_approx": I4}]}, r"scan_index: expected an int"),
        ({"scans": [{"file": "s.ply", "scan_index": 2, "T_world_scan_approx": I4}]}, r"s\.ply has no scan 2"),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": I4}], "collector": 5}, r"collector: expected an object"),
        (
            {"scans": [{"file": "s.ply", "T_world_scan_approx": I4}], "collector": {"rib_z": 5}},
            r"collector: rib_z: expected a list, got int 5",
        ),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": I4}], "collector": {"x": 5}}, r"collector: .*unknown"),
        ({"scans": [{"file": "s.ply", "T_world_scan_approx": I4}], "collector": {"length": "a"}}, r"collector: length"),
    ],
)
def test_campaign_json_with_wrong_types_names_the_key(tmp_path, scan_file, doc, match):
    (tmp_path / "c.json").write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=match) as err:
        load_campaign(tmp_path / "c.json")
    assert err.value.path == str(tmp_path / "c.json")


def test_campaign_json_not_json_or_deeply_nested(tmp_path):
    (tmp_path / "c.json").write_text('{"scans": [')
    with pytest.raises(FileFormatError, match="cannot read campaign JSON"):
        load_campaign(tmp_path / "c.json")
    (tmp_path / "d.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(FileFormatError, match="cannot read campaign JSON"):
        load_campaign(tmp_path / "d.json")


def registration_doc():
    return {"reference_scan": 0, "scans": [{"file": "a.ply", "T_world_scan": I4, "converged": True}]}


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda d: d.update(reference_scan=3), r"reference_scan: expected an integer in \[0, 0\]"),
        (lambda d: d.update(reference_scan="0"), r"reference_scan"),
        (lambda d: d.update(scans=None), r"scans: expected a non-empty list"),
        (lambda d: d["scans"].__setitem__(0, "x"), r"scans\[0\]: expected an object"),
        (lambda d: d["scans"][0].pop("T_world_scan"), r"scans\[0\] lacks 'T_world_scan'"),
        (lambda d: d["scans"][0].update(T_world_scan=[[0] * 4] * 3), r"scans\[0\]\.T_world_scan: expected a 4x4"),
        (lambda d: d["scans"][0].update(converged="yes"), r"scans\[0\]\.converged: expected true or false"),
        (lambda d: d["scans"][0].update(overlap_points=-1), r"scans\[0\]\.overlap_points"),
        (lambda d: d["scans"][0].update(residual_sigma_mm="3"), r"scans\[0\]\.residual_sigma_mm: expected a number"),
        (lambda d: d["scans"][0].update(file=7), r"scans\[0\]\.file: expected a string or null"),
        (lambda d: d.update(uncertainty_mm=[3]), r"uncertainty_mm: expected a number or null"),
    ],
)
def test_corrupt_registration_json_names_the_key(tmp_path, edit, match):
    doc = registration_doc()
    read_registration_json_from(tmp_path, doc)  # the unedited document is accepted
    edit(doc)
    with pytest.raises(FileFormatError, match=match):
        read_registration_json_from(tmp_path, doc)


def read_registration_json_from(tmp_path, doc):
    (tmp_path / "registration.json").write_text(json.dumps(doc))
    return read_registration_json(tmp_path / "registration.json")


def test_registration_json_not_json(tmp_path):
    (tmp_path / "registration.json").write_bytes(b"\xff\xfe{")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        read_registration_json(tmp_path / "registration.json")


# --------------------------------------------------------------------------------------------------
# writers refuse what their readers would refuse (they used to write it)


P = np.arange(9.0).reshape(3, 3)


@pytest.mark.parametrize("ext", ["xyz", "ply", "pts", "las", "e57"])
@pytest.mark.parametrize(
    "field,value",
    [
        ("color", np.zeros((2, 3), np.uint8)),  # XYZ wrote 3 points and read back 2
        ("intensity", np.array([0.5, 0.5], np.float32)),
        ("T_world_scan", np.diag([2.0, 1.0, 1.0, 1.0])),  # PLY/XYZ wrote a pose their reader refuses
        ("T_world_scan", np.full((4, 4), np.nan)),  # PTS wrote NaN points, read back as 0
        ("row", np.array([0, 1])),
    ],
)
def test_writers_validate_scans_fields_set_after_construction(tmp_path, ext, field, value):
    s = Scan(P, row=np.arange(3), col=np.arange(3))
    setattr(s, field, value)  # a field reassigned after the Scan was built and checked
    with pytest.raises(InputError, match=field):
        write_scans(tmp_path / f"a.{ext}", s)
    assert not (tmp_path / f"a.{ext}").exists()


def test_reader_data_that_is_no_scan_is_a_file_error(tmp_path):
    (tmp_path / "a.xyz").write_text("# grid_shape: 2 2\n# columns: x y z row col\n1 2 3 5 0\n")
    with pytest.raises(FileFormatError, match="row: grid indices must lie in"):
        read_scans(tmp_path / "a.xyz")
