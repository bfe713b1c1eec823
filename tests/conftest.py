"""Shared fixtures: a real dask cluster on localhost (two workers), started once per session."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dask_cluster import dask_available, local_dask_cluster  # noqa: E402


@pytest.fixture(scope="session")
def dask_scheduler():
    """The address of a scheduler with two one-thread workers (subprocesses, port chosen by the OS).

    Without dask.distributed the tests that need it are skipped, unless ``EAPOPT_REQUIRE_DASK=1``
    (CI installs ``eapopt[distributed]`` and sets it): then they fail.
    """
    if not dask_available():
        if os.environ.get("EAPOPT_REQUIRE_DASK") == "1":
            pytest.fail("EAPOPT_REQUIRE_DASK=1 but dask.distributed is not installed")
        pytest.skip("dask.distributed not installed (pip install 'eapopt[distributed]')")
    with local_dask_cluster(2) as address:
        yield address
