"""A Scan checks what it holds: each bad field is an InputError naming it."""

from __future__ import annotations

import numpy as np
import pytest

from troughscan import InputError, Scan
from troughscan.geometry.transforms import make, rotation_about_axis

P = np.arange(12.0).reshape(4, 3)


@pytest.mark.parametrize(
    "field,kw",
    [
        ("color", dict(color=np.zeros((3, 3), np.uint8))),
        ("color", dict(color=np.zeros((4, 4), np.uint8))),
        ("color", dict(color=np.full((4, 3), 256))),
        ("color", dict(color=np.full((4, 3), 0.5))),
        ("intensity", dict(intensity=np.zeros(5, np.float32))),
        ("intensity", dict(intensity=np.array([0, 0.5, np.nan, 1], np.float32))),
        ("intensity", dict(intensity=np.array([0, 0.5, 1.5, 1], np.float32))),
        ("intensity", dict(intensity=np.array(["a", "b", "c", "d"]))),
        ("row", dict(row=np.arange(3), col=np.arange(3))),
        ("col", dict(row=np.arange(4))),
        ("row", dict(col=np.arange(4))),
        ("row", dict(row=np.array([-1, 0, 1, 2]), col=np.arange(4))),
        ("row", dict(row=np.array([2**40, 0, 1, 2]), col=np.arange(4))),  # would wrap in int32
        ("row", dict(row=np.array([0.5, 0, 1, 2]), col=np.arange(4))),
        ("col", dict(row=np.arange(4), col=np.array([0, 1, 2, 9]), grid_shape=(4, 9))),  # outside its grid
        ("grid_shape", dict(grid_shape=(0, 5))),
        ("grid_shape", dict(grid_shape=(4,))),
        ("grid_shape", dict(grid_shape=(2.5, 4))),
        ("T_world_scan", dict(T_world_scan=np.eye(3))),
        ("T_world_scan", dict(T_world_scan=np.diag([2.0, 1, 1, 1]))),  # scaled
        ("T_world_scan", dict(T_world_scan=np.diag([-1.0, 1, 1, 1]))),  # a reflection: det −1
        ("T_world_scan", dict(T_world_scan=np.full((4, 4), np.nan))),
        ("T_world_scan", dict(T_world_scan=np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]))),  # last row
        ("name", dict(name="line one\nline two")),
        ("name", dict(name=5)),
        ("points", dict(points=np.full((4, 3), np.inf))),
        ("extra", dict(extra=[1, 2])),
    ],
)
def test_bad_field_is_an_input_error_naming_it(field, kw):
    kw = dict(kw)
    points = kw.pop("points", P)
    with pytest.raises(InputError) as err:
        Scan(points, **kw)
    assert err.value.argument == field


def test_good_fields_are_kept_and_normalised():
    T = make(rotation_about_axis([0.3, 0.1, 1.0], 2.0), [5e5, 4e6, 300.0])
    s = Scan(
        P,
        T_world_scan=T,
        row=np.array([0, 1, 2, 3], np.int64),
        col=np.array([4.0, 5.0, 6.0, 7.0]),
        intensity=np.array([0, 0.25, 0.5, 1.0], np.float32),
        color=np.array([[0, 128, 255]] * 4, np.int64),
        grid_shape=(4, 8),
        name="Stazione 2 – sud",
    )
    assert s.row.dtype == np.int32 and s.col.dtype == np.int32 and s.col.tolist() == [4, 5, 6, 7]
    assert s.color.dtype == np.uint8 and s.color[0].tolist() == [0, 128, 255]
    assert np.array_equal(s.T_world_scan, T) and s.grid_shape == (4, 8)
    assert s.validate() is s


def test_validate_catches_a_field_reassigned_after_construction():
    s = Scan(P)
    s.color = np.zeros((3, 3), np.uint8)
    with pytest.raises(InputError, match="color"):
        s.validate()
