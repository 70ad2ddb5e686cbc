import pytest

import troughscan as ts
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
