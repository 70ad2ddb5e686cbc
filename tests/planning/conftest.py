import numpy as np
import pytest

import troughscan as ts
from troughscan.focus.strips import PAPER_STRIP_Z, strip_focus
from troughscan.geometry.parts import Part
from troughscan.planning import plan_stations

#: The tests' coarse plan: 20 cm elements, a 2 m candidate grid, 1/32 scans (what each of them
#: simulates at; the plan's coverage and links do not depend on the resolution, only its point counts).
ELEMENT_SIZE = 0.2
SPACING = 2.0


@pytest.fixture(scope="session")
def element_size():
    return ELEMENT_SIZE


@pytest.fixture(scope="session")
def scanner32():
    return ts.Scanner.focus3d_120s(resolution=32)


@pytest.fixture(scope="session")
def coarse_plan(scanner32):
    return plan_stations(scanner=scanner32, element_size=ELEMENT_SIZE, spacing=SPACING)


@pytest.fixture(scope="session")
def planner_scene(coarse_plan):
    """The coarse plan's scene (collector and room at the element size): its triangles are the elements."""
    return coarse_plan.collector.mesh(resolution=ELEMENT_SIZE)


#: Strip width of the Δx fits (m): the paper's.
STRIP_WIDTH = 0.05


def planted_delta_x_of(reference, n_points=400_000, seed=0):
    """The planted Δx per strip (mm): the strip fit of the loaded rear face itself (``reference``: the
    simulation's reference mesh, with part labels), sampled uniformly by area near the strips,
    noise-free and so fitted without the 3σ clip. Neither the stations' sampling nor the clip enters
    it: the noise-free strip is not a parabola, so a fit of the scans' own true points weights its
    shape by where the stations put their points, and a 3σ clip of noise-free residuals cuts the
    shape itself (up to 1.4 mm of Δx)."""
    ref = reference
    rear = np.flatnonzero(ref.parts == int(Part.REAR))
    tri = ref.vertices[ref.triangles[rear]]
    z = tri[:, :, 2]
    near = np.zeros(rear.size, dtype=bool)
    for zc in PAPER_STRIP_Z:
        near |= (z.min(axis=1) <= zc + STRIP_WIDTH) & (z.max(axis=1) >= zc - STRIP_WIDTH)
    tri = tri[near]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    k = rng.choice(tri.shape[0], size=n_points, p=area / area.sum())
    u, v = rng.random(n_points), rng.random(n_points)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[k]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return np.array(
        [p.delta_x_mm for p in strip_focus(pts, width=STRIP_WIDTH, nominal_focal_length=1.71, sigma_clip=None)]
    )


@pytest.fixture(scope="session")
def planted_delta_x():
    """:func:`planted_delta_x_of`: the planted Δx per strip (mm) of a reference mesh."""
    return planted_delta_x_of
