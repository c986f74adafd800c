"""Test-suite configuration: ``--run-long`` un-skips tests marked ``long``; the ``engine`` fixture."""

import math
import os

import pytest


@pytest.fixture(params=["cells", "lists"])
def engine(request, monkeypatch):
    """Run the test on both 3D event loops, cells and neighbour lists (the packing fraction from
    which Simulation defaults to lists set to 0 or infinity); a module asks for it with
    ``pytestmark = pytest.mark.usefixtures("engine")``."""
    # by its dotted name: the engine is imported only by the tests that use this fixture
    monkeypatch.setattr(
        "solver.simulation.NEIGHBOUR_LIST_MIN_NU", 0.0 if request.param == "lists" else math.inf
    )
    return request.param


def pytest_addoption(parser):
    parser.addoption(
        "--run-long",
        action="store_true",
        default=False,
        help="also run tests marked `long` (skipped by default)",
    )


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-long") or os.environ.get("COOLGAS_RUN_LONG", "") not in ("", "0"):
        return
    skip = pytest.mark.skip(reason="long test: use --run-long (or COOLGAS_RUN_LONG=1)")
    for item in items:
        if "long" in item.keywords:
            item.add_marker(skip)
