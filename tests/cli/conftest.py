"""A small simulated campaign taken through the command line once per session: 4 of the paper's 12
stations at 1/32 on a coarse collector mesh, registered and inspected (≈ 20 s on 2 cores)."""

import pytest

import troughscan as ts
from troughscan.cli import main
from troughscan.scanner.instrument import Scanner


@pytest.fixture(scope="session")
def campaign_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "sim"
    sim = ts.simulate_campaign(
        load="gravity",
        scanner=Scanner.focus3d_120s(resolution=32),
        seed=3,
        resolution=(0.1, 0.25),
        stations=[0, 1, 2, 3],
    )
    sim.write(out)
    return out


@pytest.fixture(scope="session")
def register_dir(campaign_dir):
    out = campaign_dir.parent / "reg"
    assert main(["register", str(campaign_dir / "campaign.json"), "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def inspect_dir(campaign_dir, register_dir):
    out = campaign_dir.parent / "insp"
    cloud, reference = register_dir / "merged.ply", campaign_dir / "reference.ply"
    assert (
        main(["inspect", str(cloud), "--reference", str(reference), "--out", str(out), "--quiet", "--no-figures"]) == 0
    )
    return out
