import numpy as np
import pytest

import troughscan as ts


@pytest.fixture(scope="session")
def collector():
    return ts.Collector.paper_prototype()


@pytest.fixture(scope="session")
def scene(collector):
    return collector.mesh(load=ts.LoadCase.gravity())


@pytest.fixture(scope="session")
def scene_index(scene):
    return scene.index()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
