"""File formats: E57 (third-party files), PLY, LAS/LAZ, XYZ/PTS round trips, FE meshes, bad input."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from troughscan import FileFormatError, InputError, Part, Scan
from troughscan.geometry.transforms import make, rotation_about_axis
from troughscan.io import (
    EmptyCloudWarning,
    UnitsError,
    UnitsWarning,
    estimate_read_bytes,
    read_displacement_csv,
    read_fe,
    read_mesh,
    read_scans,
    write_mesh,
    write_scans,
)
from troughscan.io.scans import concatenate_scans as merge_scans

DATA = Path(__file__).parent.parent / "data"
#: Third-party E57 files (copied from the project's shared data with their licence terms, see
#: tests/data/e57/README.md), so that the reader is always tested against files nobody here wrote.
E57_DIR = DATA / "e57"


def read_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EmptyCloudWarning)
        return read_scans(path, **kw)


def simulated_scan(n=2000, seed=0, name="station 03", georef=True) -> Scan:
    """A scan like the simulator's: grid indices, float32 intensity, a georeferenced pose."""
    rng = np.random.default_rng(seed)
    T = make(
        rotation_about_axis([0.1, -0.2, 1.0], 0.83),
        [512345.678901, 4123456.789012, 301.2345] if georef else [1.5, -2.0, 3.6],
    )
    return Scan(
        points=rng.normal(size=(n, 3)) * [5.0, 5.0, 1.5] + [6.0, 0.0, 0.0],
        T_world_scan=T,
        row=rng.integers(0, 2169, n).astype(np.int32),
        col=rng.integers(0, 5120, n).astype(np.int32),
        intensity=rng.random(n).astype(np.float32),
        color=rng.integers(0, 256, (n, 3)).astype(np.uint8),
        name=name,
        grid_shape=(2169, 5120),
        extra={"part": rng.integers(0, 5, n).astype(np.uint8), "range_true_m": rng.random(n) * 20.0},
    )


# --------------------------------------------------------------------------------------------------
# third-party E57 files


def test_bunny_double_and_int19_decode_to_the_same_cloud():
    (a,), (b,) = read_scans(E57_DIR / "bunnyDouble.e57"), read_scans(E57_DIR / "bunnyInt19.e57")
    assert len(a) == len(b) == 30571
    assert np.abs(a.points - b.points).max() <= 0.5e-6 + 1e-12  # Int19 with scale 1e-6 m
    assert np.allclose(a.points.min(axis=0), [-0.094689, 0.040011, -0.061873], atol=1e-9)
    assert np.allclose(a.points.max(axis=0), [0.061009, 0.187321, 0.058799], atol=1e-9)
    assert np.array_equal(a.T_world_scan, np.eye(4)) and a.extra["invalid_count"] == 0
    assert a.name == "bunny" and a.extra["source"]["format"] == "e57"


def test_faro_subsample_keeps_georeferenced_coordinates_exactly(tmp_path):
    (s,) = read_scans(E57_DIR / "tinyCartesianFloatRgb.e57")
    assert len(s) == 2090
    # single-precision in the file: every coordinate is a float32 value, decoded without change
    assert np.array_equal(s.points.astype(np.float32).astype(np.float64), s.points)
    # the bounds CloudCompare wrote in the header are hit exactly
    assert s.points[:, 2].min() == 295.5246887207031 and s.points[:, 2].max() == 298.53216552734375
    assert s.points[:, 0].min() == -9.779529571533203 and s.points[:, 1].max() == 7.51546049118042
    assert s.color.dtype == np.uint8 and s.color[0].tolist() == [219, 218, 222]
    out = tmp_path / "copy.e57"
    write_scans(out, [s])
    (t,) = read_scans(out)
    assert np.array_equal(t.points, s.points) and np.array_equal(t.color, s.color)


def test_spherical_file_converts_to_cartesian():
    import pye57

    (s,) = read_scans(E57_DIR / "tiny_spherical.e57")
    raw = pye57.E57(str(E57_DIR / "tiny_spherical.e57")).read_scan_raw(0)
    valid = raw["sphericalInvalidState"] == 0
    assert len(s) == int(valid.sum()) == 180 and s.extra["invalid_count"] == 180
    assert s.extra["source"]["coordinates"] == "spherical"
    assert np.allclose(np.linalg.norm(s.points, axis=1), 1.0, atol=1e-15)
    r, az, el = (raw[k][valid] for k in ("sphericalRange", "sphericalAzimuth", "sphericalElevation"))
    # ASTM E2807: x = r cos(el) cos(az), y = r cos(el) sin(az), z = r sin(el)
    expected = np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)])
    assert np.abs(s.points - expected).max() <= 1e-15
    assert s.points[0].tolist() == [1.0, 0.0, 0.0]  # azimuth 0, elevation 0 lies on +x


def test_edge_files_error_empty_or_filtered():
    with pytest.raises(FileFormatError, match=r"corrupt_crc\.e57.*checksum"):
        read_scans(E57_DIR / "edge" / "corrupt_crc.e57")
    with pytest.warns(EmptyCloudWarning, match="no scans"):
        assert read_scans(E57_DIR / "edge" / "empty.e57") == []
    with pytest.warns(EmptyCloudWarning, match="no points"):
        (z,) = read_scans(E57_DIR / "edge" / "ZeroPoints.e57")
    assert len(z) == 0 and z.points.shape == (0, 3)
    (one,) = read_scans(E57_DIR / "edge" / "cartesian_invalid_state_single.e57")
    assert one.points.tolist() == [[-1.0, -2.0, -3.0]] and one.extra["invalid_count"] == 2


def test_stride_streams_every_kth_point_and_memory_estimate():
    (full,) = read_scans(E57_DIR / "bunnyDouble.e57")
    (sub,) = read_scans(E57_DIR / "bunnyDouble.e57", stride=7)
    assert np.array_equal(sub.points, full.points[::7])
    need = estimate_read_bytes(E57_DIR / "bunnyDouble.e57")
    assert 30571 * 24 <= need <= 30571 * 200
    with pytest.raises(FileFormatError, match="memory"):
        read_scans(E57_DIR / "bunnyDouble.e57", max_bytes=need // 2)


def test_truncated_e57_is_a_clear_error(tmp_path):
    data = (E57_DIR / "bunnyDouble.e57").read_bytes()
    for k, cut in enumerate((len(data) // 2, 4096, 100, len(data) - 1)):
        p = tmp_path / f"cut{k}.e57"
        p.write_bytes(data[:cut])
        with pytest.raises(FileFormatError, match=p.name):
            read_scans(p)


# --------------------------------------------------------------------------------------------------
# writing E57 like a scanner, and round trips


def test_e57_campaign_round_trip_is_bit_exact_and_readable_by_pye57(tmp_path):
    import pye57

    scans = [simulated_scan(seed=1, name="S01"), simulated_scan(n=500, seed=2, name="S02")]
    scans[1].extra["hit"] = np.arange(500) % 3 == 0  # bool property
    out = tmp_path / "campaign.e57"
    write_scans(out, scans)
    back = read_scans(out)
    assert [b.name for b in back] == ["S01", "S02"]
    for s, b in zip(scans, back):
        assert np.array_equal(b.points, s.points) and np.array_equal(b.T_world_scan, s.T_world_scan)
        assert np.array_equal(b.row, s.row) and np.array_equal(b.col, s.col) and b.grid_shape == (2169, 5120)
        assert b.intensity.dtype == np.float32 and np.array_equal(b.intensity, s.intensity)
        assert np.array_equal(b.color, s.color)
        for k, v in s.extra.items():
            assert b.extra[k].dtype == v.dtype and np.array_equal(b.extra[k], v)
    # an independent reader applies the standard pose (quaternion + translation) to the same world points
    e = pye57.E57(str(out))
    assert e.scan_count == 2
    d = e.read_scan(0, intensity=True, row_column=True, ignore_missing_fields=True)
    world = np.column_stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]])
    assert np.abs(world - scans[0].points_world()).max() < 1e-8
    assert np.array_equal(e.get_header(0).translation, scans[0].T_world_scan[:3, 3])
    assert np.array_equal(d["rowIndex"], scans[0].row)


@pytest.mark.parametrize(
    "name,kw",
    [("c.ply", {}), ("c_ascii.ply", {"binary": False}), ("c.xyz", {}), ("c.txt", {}), ("c.csv", {}), ("c.e57", {})],
)
def test_single_scan_round_trip_is_bit_exact(tmp_path, name, kw):
    s = simulated_scan(seed=3)
    write_scans(tmp_path / name, s, **kw)
    (b,) = read_scans(tmp_path / name)
    assert np.array_equal(b.points, s.points), "georeferenced-pose scan coordinates must survive bit-exact"
    assert np.array_equal(b.T_world_scan, s.T_world_scan)
    assert np.array_equal(b.row, s.row) and np.array_equal(b.col, s.col) and b.grid_shape == s.grid_shape
    assert np.array_equal(b.intensity, s.intensity) and np.array_equal(b.color, s.color)
    assert b.name == s.name
    for k, v in s.extra.items():
        assert np.array_equal(b.extra[k], v), k


def test_world_frame_georeferenced_coordinates_bit_exact(tmp_path):
    s = simulated_scan(seed=4)
    world = s.points_world()  # ~5e5, 4e6 m
    for name in ("w.ply", "w.xyz", "w.e57", "w.pts"):
        write_scans(tmp_path / name, s, frame="world") if name != "w.pts" else write_scans(tmp_path / name, s)
        (b,) = read_scans(tmp_path / name)
        assert np.array_equal(b.points, world), name
        assert np.array_equal(b.T_world_scan, np.eye(4))


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_round_trip_is_exact_to_the_quantisation(tmp_path, ext):
    s = simulated_scan(seed=5)
    write_scans(tmp_path / f"a.{ext}", s)
    (b,) = read_scans(tmp_path / f"a.{ext}")
    scale = b.extra["source"]["scale"]
    assert np.all(scale == 1e-5) and b.extra["source"]["format"] == ext
    assert np.abs(b.points - s.points).max() <= scale[0] / 2 * (1 + 1e-6)
    assert np.array_equal(b.T_world_scan, s.T_world_scan) and b.grid_shape == s.grid_shape
    assert np.array_equal(b.row, s.row) and np.array_equal(b.color, s.color)
    assert np.abs(b.intensity - s.intensity).max() <= 0.5 / 65535 + 1e-7
    assert np.array_equal(b.extra["range_true_m"], s.extra["range_true_m"])
    # re-writing a LAS-read scan reuses its scale/offset: the second round trip is bit-exact
    write_scans(tmp_path / f"b.{ext}", b)
    (c,) = read_scans(tmp_path / f"b.{ext}")
    assert np.array_equal(c.points, b.points)
    # a strided read of a gridded scan keeps every column of 3 (r × c = 1 × 3), renumbered
    (st,) = read_scans(tmp_path / f"a.{ext}", stride=3)
    keep = b.col % 3 == 0
    assert np.array_equal(st.points, b.points[keep]) and np.array_equal(st.col, b.col[keep] // 3)
    assert st.grid_shape == (b.grid_shape[0], -(-b.grid_shape[1] // 3))


def test_las_offset_keeps_utm_coordinates_to_the_scale(tmp_path):
    s = Scan(points=np.array([[512345.678901234, 4123456.789012345, 301.23456789], [512399.1, 4123401.2, 299.9]]))
    write_scans(tmp_path / "utm.las", s)
    (b,) = read_scans(tmp_path / "utm.las")
    assert np.abs(b.points - s.points).max() <= 0.5e-5 * (1 + 1e-6)


def test_pts_blocks_and_intensity(tmp_path):
    a, b = simulated_scan(n=300, seed=6, georef=False), simulated_scan(n=200, seed=7, georef=False)
    write_scans(tmp_path / "two.pts", [a, b])
    r = read_scans(tmp_path / "two.pts")
    assert [len(x) for x in r] == [300, 200]
    assert np.array_equal(r[0].points, a.points_world()) and np.array_equal(r[1].color, b.color)
    assert np.abs(r[0].intensity - a.intensity).max() <= 0.5 / 4095 + 1e-7


def test_several_scans_into_a_single_cloud_format_are_merged_in_world(tmp_path):
    a, b = simulated_scan(n=300, seed=8, georef=False), simulated_scan(n=200, seed=9, georef=False)
    write_scans(tmp_path / "m.ply", [a, b])
    (m,) = read_scans(tmp_path / "m.ply")
    assert np.array_equal(m.points, np.concatenate([a.points_world(), b.points_world()]))
    assert m.extra["scan_index"].tolist() == [0] * 300 + [1] * 200
    merged = merge_scans([a, b])
    assert merged.extra["scan_names"] == [a.name, b.name]
    with pytest.raises(InputError, match="frame"):
        write_scans(tmp_path / "m2.ply", [a, b], frame="scan")


def test_foreign_ply_float32_and_cloudcompare_names(tmp_path):
    from plyfile import PlyData, PlyElement

    n = 50
    rng = np.random.default_rng(10)
    v = np.empty(
        n,
        dtype=[
            ("x", "f4"),
            ("y", "f4"),
            ("z", "f4"),
            ("scalar_Intensity", "f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            ("nx", "f4"),
            ("ny", "f4"),
            ("nz", "f4"),
        ],
    )
    for k in ("x", "y", "z", "nx", "ny", "nz"):
        v[k] = rng.normal(size=n)
    v["scalar_Intensity"] = rng.integers(0, 256, n)
    v["scalar_Intensity"][0], v["scalar_Intensity"][1] = 0, 255
    v["red"] = v["green"] = v["blue"] = 7
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "cc.ply"))
    (s,) = read_scans(tmp_path / "cc.ply")
    assert s.points.dtype == np.float64 and np.array_equal(s.points[:, 0], v["x"].astype(np.float64))
    assert s.intensity.min() == 0.0 and s.intensity.max() == 1.0 and s.extra["source"]["intensity_limits"] == (0, 255)
    assert np.array_equal(s.extra["nx"], v["nx"]) and s.color[0].tolist() == [7, 7, 7]


def test_foreign_text_clouds(tmp_path):
    (tmp_path / "plain.xyz").write_text("1 2 3 0.5 10 20 30\n4 5 6 0.25 40 50 60\n")
    (s,) = read_scans(tmp_path / "plain.xyz")
    assert s.points.tolist() == [[1, 2, 3], [4, 5, 6]] and s.intensity.tolist() == [0.5, 0.25]
    assert s.color.tolist() == [[10, 20, 30], [40, 50, 60]]
    (tmp_path / "cc.txt").write_text("//X,Y,Z,R,G,B\n1.5,2,3,1,2,3\n")
    (c,) = read_scans(tmp_path / "cc.txt")
    assert c.points.tolist() == [[1.5, 2, 3]] and c.color.tolist() == [[1, 2, 3]] and c.intensity is None


# --------------------------------------------------------------------------------------------------
# units


def test_millimetre_cloud_is_flagged_and_converted(tmp_path):
    s = simulated_scan(seed=11, georef=False)
    mm = Scan(points=s.points * 1000.0, T_world_scan=make(np.eye(3), [1500.0, 0.0, 3600.0]))
    write_scans(tmp_path / "mm.ply", mm)
    with pytest.raises(UnitsError, match=r"mm\.ply.*millimetres.*units='mm'"):
        read_scans(tmp_path / "mm.ply")
    (m,) = read_scans(tmp_path / "mm.ply", units="mm")
    assert np.allclose(m.points, s.points, rtol=1e-15, atol=1e-12)
    assert np.allclose(m.T_world_scan[:3, 3], [1.5, 0.0, 3.6]) and m.extra["source"]["units"] == "mm"
    (kept,) = read_scans(tmp_path / "mm.ply", units="m")
    assert np.array_equal(kept.points, mm.points)
    with pytest.raises(InputError, match="units"):
        read_scans(tmp_path / "mm.ply", units="furlong")


# --------------------------------------------------------------------------------------------------
# bad input


def test_bad_files_give_file_format_errors_naming_the_file(tmp_path):
    s = simulated_scan(n=100, seed=12, georef=False)
    write_scans(tmp_path / "good.ply", s)
    write_scans(tmp_path / "good.las", s)
    write_scans(tmp_path / "good.laz", s)
    ply = (tmp_path / "good.ply").read_bytes()
    las = (tmp_path / "good.las").read_bytes()
    laz = (tmp_path / "good.laz").read_bytes()
    cases = {
        "unknown.foo": b"1 2 3\n",
        "zero.e57": b"",
        "zero.ply": b"",
        "zero.las": b"",
        "zero.xyz": b"",
        "ply_named.e57": ply,
        "e57_named.las": b"ASTM-E57" + bytes(2000),
        "text_named.ply": b"hello\n",
        "cut.ply": ply[: len(ply) // 2],
        "cut.las": las[: len(las) // 2],
        "cut.laz": laz[: len(laz) // 2],
        "bad_line.xyz": b"1 2 3\n4 five 6\n",
        "two_cols.xyz": b"1 2\n3 4\n",
        "short.pts": b"5\n1 2 3\n4 5 6\n",
        "bad.pts": b"x y z\n",
        "binary.xyz": bytes(range(256)) * 4,
        "noz.ply": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
    }
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(FileFormatError, match=name.replace(".", r"\.")):
            read_scans(p)
    with pytest.raises(FileFormatError, match="does not exist"):
        read_scans(tmp_path / "missing.e57")
    with pytest.raises(FileFormatError, match="unknown point-cloud extension"):
        write_scans(tmp_path / "out.foo", s)


def test_writing_over_an_input_is_refused(tmp_path):
    s = simulated_scan(n=10, seed=13, georef=False)
    write_scans(tmp_path / "in.ply", s)
    before = (tmp_path / "in.ply").read_bytes()
    with pytest.raises(ValueError, match="overwrite an input"):
        write_scans(tmp_path / "in.ply", s, inputs=[tmp_path / "in.ply"])
    assert (tmp_path / "in.ply").read_bytes() == before


def test_memory_estimates_cover_every_format(tmp_path):
    s = simulated_scan(n=1000, seed=14, georef=False)
    for name in ("e.ply", "e.las", "e.laz", "e.xyz"):
        write_scans(tmp_path / name, s)
        assert 1000 * 24 <= estimate_read_bytes(tmp_path / name) <= 1000 * 2000, name
        with pytest.raises(FileFormatError, match="memory"):
            read_scans(tmp_path / name, max_bytes=1000)


# --------------------------------------------------------------------------------------------------
# FE reference meshes


def _signed_volume(mesh) -> float:
    v, t = mesh.vertices, mesh.triangles
    return float(np.einsum("ij,ij->i", v[t[:, 0]], np.cross(v[t[:, 1]], v[t[:, 2]])).sum() / 6.0)


def test_abaqus_fixture_with_displacement_csv():
    inp, csv = DATA / "trough_strip.inp", DATA / "trough_strip_U.csv"
    model = read_fe(inp)
    assert model.ignored == {"line": 2} and model.triangles.shape == (10, 3)
    assert sorted(model.node_ids.tolist()) == list(range(101, 112))
    with pytest.warns(UnitsWarning, match="millimetres"):
        mesh = read_mesh(inp)
    assert mesh.num_triangles == 10 and (mesh.parts == Part.RIB).sum() == 2
    assert np.allclose(mesh.vertices.max(axis=0), [0.14619883040935673, 1.0, 2.0], rtol=0, atol=1e-15)
    deformed = read_mesh(inp, displacement=csv, scale=10.0, units="mm")
    i = int(np.argmin(np.linalg.norm(mesh.vertices - [0.14619883040935673, 1.0, 2.0], axis=1)))
    # node 109: X = (146.198…, 1000, 2000) mm, U = (0.5, 0.1, -1.0) mm, ×10
    assert np.allclose(deformed.vertices[i], [(146.19883040935673 + 5.0) / 1000, 1.001, 1.99], rtol=0, atol=1e-15)
    assert np.array_equal(read_mesh(inp, displacement=csv, scale=0.0, units="mm").vertices, mesh.vertices)
    table = read_displacement_csv(csv)
    assert table.values.shape == (11, 3) and table.node_ids[0] == 109


def test_displacement_table_errors(tmp_path):
    inp = DATA / "trough_strip.inp"
    lines = (DATA / "trough_strip_U.csv").read_text().splitlines()
    (tmp_path / "missing.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(FileFormatError, match="1 surface nodes have no displacement.*111"):
        read_mesh(inp, displacement=tmp_path / "missing.csv", units="mm")
    (tmp_path / "unknown.csv").write_text("\n".join(lines + ["999, 0, 0, 0"]) + "\n")
    with pytest.raises(FileFormatError, match="not in the mesh.*999"):
        read_mesh(inp, displacement=tmp_path / "unknown.csv", units="mm")
    (tmp_path / "bad.csv").write_text("\n".join(lines[:3] + ["105, 0.25, oops, 1"]) + "\n")
    with pytest.raises(FileFormatError, match="line 4"):
        read_mesh(inp, displacement=tmp_path / "bad.csv", units="mm")
    with pytest.raises(FileFormatError, match="no such file, and no such point-data field"):
        read_mesh(inp, displacement="U", units="mm")


SOLIDS = {
    "C3D8": (
        "1,0,0,0\n2,1,0,0\n3,1,1,0\n4,0,1,0\n5,0,0,1\n6,1,0,1\n7,1,1,1\n8,0,1,1\n",
        "1, 1,2,3,4,5,6,7,8\n",
        12,
        1.0,
    ),
    "C3D6": (
        "1,0,0,0\n2,1,0,0\n3,1,1,0\n4,0,1,0\n5,0,0,1\n6,1,0,1\n7,1,1,1\n8,0,1,1\n",
        "1, 1,2,3,5,6,7\n2, 1,3,4,5,7,8\n",
        12,
        1.0,
    ),  # two wedges: the shared diagonal face is internal
    "C3D4": ("1,0,0,0\n2,1,0,0\n3,0,1,0\n4,0,0,1\n", "1, 1,2,3,4\n", 4, 1.0 / 6.0),
    "C3D10": (
        "1,0,0,0\n2,1,0,0\n3,0,1,0\n4,0,0,1\n5,.5,0,0\n6,.5,.5,0\n7,0,.5,0\n8,0,0,.5\n9,.5,0,.5\n10,0,.5,.5\n",
        "1, 1,2,3,4,5,6,7,8,9,10\n",
        16,
        1.0 / 6.0,
    ),
}


@pytest.mark.parametrize("etype", sorted(SOLIDS))
def test_solids_are_skinned_outward(tmp_path, etype):
    nodes, elems, ntri, volume = SOLIDS[etype]
    p = tmp_path / f"{etype}.inp"
    p.write_text(f"*Node\n{nodes}*Element, type={etype}\n{elems}")
    mesh = read_mesh(p)
    assert mesh.num_triangles == ntri
    assert _signed_volume(mesh) == pytest.approx(volume, rel=1e-12)  # > 0: normals point out
    with pytest.raises(FileFormatError, match="no surface elements"):
        read_mesh(p, solids="ignore")


def test_hex20_skin_uses_mid_side_nodes(tmp_path):
    c = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
    pts = np.vstack([c, [(c[a] + c[b]) / 2 for a, b in edges]])
    nodes = "".join(f"{i + 1}, {x:.17g}, {y:.17g}, {z:.17g}\n" for i, (x, y, z) in enumerate(pts.tolist()))
    conn = ", ".join(str(i + 1) for i in range(20))
    p = tmp_path / "hex20.inp"
    p.write_text(
        f"*Node\n{nodes}*Element, type=C3D20R\n1, {conn[: conn.index('16') - 1]}\n{conn[conn.index('16') :]}\n"
    )
    mesh = read_mesh(p)
    assert mesh.num_triangles == 36 and mesh.vertices.shape[0] == 20
    assert _signed_volume(mesh) == pytest.approx(1.0, rel=1e-12)


def test_abaqus_instances_are_placed(tmp_path):
    p = tmp_path / "asm.inp"
    p.write_text(
        "*Part, name=Panel\n*Node\n1,0,0,0\n2,1,0,0\n3,1,1,0\n4,0,1,0\n*Element, type=S4R, elset=RIBS\n"
        "1,1,2,3,4\n*End Part\n*Assembly, name=A\n*Instance, name=Panel-1, part=Panel\n 10., 0., 0.\n"
        " 0., 0., 0., 0., 0., 1., 90.\n*End Instance\n*End Assembly\n"
    )
    mesh = read_mesh(p)
    # translated by +10 x, then rotated 90° about z through the origin: (x, y) -> (-y, x)
    assert np.allclose(np.sort(mesh.vertices[:, 1]), [10, 10, 11, 11], atol=1e-12)
    assert np.allclose(np.sort(mesh.vertices[:, 0]), [-1, -1, 0, 0], atol=1e-12)
    assert (mesh.parts == Part.RIB).all()


def test_vtu_point_data_displacement_and_quadratic_shells(tmp_path):
    import meshio

    pts = np.array(
        [
            [0, 0, 0],
            [2, 0, 0],
            [2, 2, 0],
            [0, 2, 0],
            [1, 0, 0.1],
            [2, 1, 0.1],
            [1, 2, 0.1],
            [0, 1, 0.1],
            [3, 0, 0],
            [3, 2, 0],
            [0, 3, 0],
        ],
        float,
    )
    U = np.zeros_like(pts)
    U[:, 2] = np.arange(len(pts)) * 0.01
    cells = [
        ("quad8", np.array([[0, 1, 2, 3, 4, 5, 6, 7]])),
        ("triangle", np.array([[1, 8, 9]])),
        ("line", np.array([[3, 10]])),
    ]
    meshio.write(str(tmp_path / "fe.vtu"), meshio.Mesh(pts, cells, point_data={"U": U}))
    model = read_fe(tmp_path / "fe.vtu")
    assert model.triangles.shape == (7, 3) and model.ignored == {"line": 1}
    mesh = read_mesh(tmp_path / "fe.vtu", displacement="U", scale=2.0)
    assert mesh.vertices.shape[0] == 10  # node 10 belongs only to the beam
    assert np.allclose(np.sort(mesh.vertices[:, 2]), np.sort((pts + 2 * U)[:10, 2]), atol=1e-15)
    with pytest.raises(FileFormatError, match=r"fields: \['U'\]"):
        read_mesh(tmp_path / "fe.vtu", displacement="V")


@pytest.mark.parametrize("ext", [".vtu", ".ply", ".stl", ".obj"])
def test_mesh_write_read_round_trip(tmp_path, ext):
    from troughscan import TriangleMesh

    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.25], [0, 1, 0.5]], float) + [0.1, 0.2, 0.3]
    mesh = TriangleMesh(v, np.array([[0, 1, 2], [0, 2, 3]]), np.array([Part.REAR, Part.RIB], np.uint8))
    write_mesh(tmp_path / f"m{ext}", mesh)
    back = read_mesh(tmp_path / f"m{ext}")
    if ext == ".stl":
        assert np.allclose(back.vertices[np.lexsort(back.vertices.T)], v[np.lexsort(v.T)], atol=1e-7)
    else:
        assert np.array_equal(back.vertices, v) and np.array_equal(back.triangles, mesh.triangles)
    if ext in (".vtu", ".ply"):
        assert np.array_equal(back.parts, mesh.parts)


def test_bad_mesh_files(tmp_path):
    cases = {
        "x.foo": b"solid",
        "empty.stl": b"",
        "junk.vtu": b"<not xml",
        "junk.inp": b"hello\n",
        "undefined_node.inp": b"*Node\n1,0,0,0\n*Element, type=S3\n1,1,2,3\n",
        "beams.inp": b"*Node\n1,0,0,0\n2,1,0,0\n*Element, type=B31\n1,1,2\n",
        "badnode.inp": b"*Node\n1,0,zero,0\n",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(FileFormatError, match=name.replace(".", r"\.")):
            read_mesh(tmp_path / name)


@pytest.mark.parametrize("ext", [".e57", ".ply", ".las", ".laz", ".xyz", ".pts"])
def test_bare_and_empty_scans_round_trip(tmp_path, ext):
    bare = Scan(points=np.array([[1.0, 2.0, 3.0], [0.1, 0.2, 0.3]]), name="bare")
    write_scans(tmp_path / f"bare{ext}", bare)
    (b,) = read_scans(tmp_path / f"bare{ext}")
    assert np.allclose(b.points, bare.points, rtol=0, atol=0.5e-5 * (1 + 1e-6))
    assert b.row is None and b.color is None
    write_scans(tmp_path / f"empty{ext}", Scan(points=np.zeros((0, 3)), name="none"))
    with pytest.warns(EmptyCloudWarning, match="no points"):
        (e,) = read_scans(tmp_path / f"empty{ext}")
    assert len(e) == 0


def test_non_finite_points_are_dropped_and_counted(tmp_path):
    (tmp_path / "holes.xyz").write_text("1 2 3 0.5\nnan nan nan 0\n4 5 6 0.25\n")
    with pytest.warns(UserWarning, match="dropped 1 points with NaN"):
        (s,) = read_scans(tmp_path / "holes.xyz")
    assert s.points.tolist() == [[1, 2, 3], [4, 5, 6]] and s.intensity.tolist() == [0.5, 0.25]
    assert s.extra["invalid_count"] == 1
