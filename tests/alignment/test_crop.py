"""The CLI's --crop parsed into a CollectorBox, and the box's own checks (issue 12, item 1)."""

import json

import numpy as np
import pytest

import troughscan as ts
from troughscan.alignment import CollectorBox, parse_crop
from troughscan.errors import InputError
from troughscan.geometry.parts import Part
from troughscan.geometry.transforms import make, rotation_about_axis
from troughscan.registration.merge import FLOOR_CLEARANCE, collector_region, region_mask


@pytest.fixture(scope="module")
def reference():
    return ts.Collector.paper_prototype().mesh(resolution=(0.1, 0.2), include_room=False)


def test_auto_is_the_structure_extent_plus_the_margin(reference):
    box = parse_crop("auto", reference)
    v = reference.vertices[np.unique(reference.triangles[np.isin(reference.parts, list(Part.structure()))])]
    np.testing.assert_allclose(box.lo, v.min(axis=0) - 0.1)
    np.testing.assert_allclose(box.hi, v.max(axis=0) + 0.1)
    # With the floor known (y = −3.2 m), the box stops 8 cm above it, as collector_region does.
    floored = CollectorBox.from_mesh(reference, floor_y=-3.2)
    assert floored.lo[1] == pytest.approx(max(v[:, 1].min() - 0.1, -3.2 + FLOOR_CLEARANCE))
    c = ts.Collector.paper_prototype()
    np.testing.assert_array_equal(CollectorBox.from_collector(c).lo, collector_region(c)[0])


def test_explicit_bounds_and_none():
    box = parse_crop(" -0.5, 1.5 ,-3,3.2, -6.2,6.2 ")
    np.testing.assert_array_equal(box.lo, [-0.5, -3.0, -6.2])
    np.testing.assert_array_equal(box.hi, [1.5, 3.2, 6.2])
    np.testing.assert_array_equal(box.T_cloud_collector, np.eye(4))
    assert parse_crop("none") is None and parse_crop("NONE") is None
    assert json.loads(json.dumps(box.crop(np.zeros((2, 3))).to_dict()))["kept_points"] == 2


@pytest.mark.parametrize("text", ["1,2,3", "a,b,c,d,e,f", "1,0,0,1,0,1", "", "1,2,3,4,5,6,7"])
def test_bad_crop_text_is_an_input_error(text):
    with pytest.raises(InputError, match="crop|lo/hi"):
        parse_crop(text)


def test_auto_needs_the_reference():
    with pytest.raises(InputError, match="reference"):
        parse_crop("auto")
    with pytest.raises(InputError, match="TriangleMesh"):
        CollectorBox.from_mesh("model.ply")


def test_a_posed_box_is_the_region_of_the_moved_world(rng):
    box = CollectorBox([-1.0, -2.0, -3.0], [1.0, 2.0, 3.0])
    pts = rng.uniform(-4, 4, (5000, 3))
    pts[0] = np.nan
    inside = np.all((pts >= box.lo) & (pts <= box.hi), axis=1)
    M = make(rotation_about_axis([1.0, -1.0, 2.0], 0.7), [10.0, 0.0, -5.0])
    # region_mask(region, T_world_points, points): points given in the collector frame, mapped by M.
    np.testing.assert_array_equal(region_mask(box.posed(M), M, pts), inside)
    np.testing.assert_array_equal(region_mask((box.lo, box.hi), np.eye(4), pts), inside)
    assert not region_mask(box, np.eye(4), pts)[0]  # a NaN point is outside
