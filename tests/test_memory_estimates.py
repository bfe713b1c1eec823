"""The memory estimates that refuse too-big work, checked against measured peaks (tracemalloc) at
small sizes: the estimate of the part that grows with the request is at least what the work takes
(else the check refuses too late) and at most FACTOR_HIGH times it (else it refuses work the
machine can do).  tests/benchmarks/bench_memory.py prints the same ratios at larger sizes."""

from __future__ import annotations

import gc
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import eapopt as ea
from eapopt._util.memory_budget import BYTES_PER_SAMPLE

sys.path.insert(0, str(Path(__file__).resolve().parent / "benchmarks"))
from bench_memory import FACTOR_HIGH, FACTOR_LOW  # noqa: E402


def _peak(job) -> int:
    gc.collect()
    tracemalloc.start()
    try:
        job()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _marginal(job_of_n, sizes) -> float:
    """Measured bytes per unit of size between two sizes (the fixed part cancels)."""
    lo, hi = (_peak(lambda n=n: job_of_n(n)) for n in sizes)
    return (hi - lo) / (sizes[1] - sizes[0])


def _ratio_ok(estimate_each: float, measured_each: float) -> None:
    ratio = estimate_each / measured_each
    assert FACTOR_LOW <= ratio <= FACTOR_HIGH, f"estimate/measured = {ratio:.2f}"


def test_simulation_estimate_per_sample():
    from eapopt.study import paper_design

    m, d = ea.paper_model(), paper_design().pid
    ea.simulate(m, d, ea.step(0.8, duration=1.0))
    measured = _marginal(lambda n: ea.simulate(m, d, ea.step(0.8, duration=n * m.Ts)), (2_000, 8_000))
    assert measured > 100  # the loop's lists and rows: well above the 48 bytes of its six output rows
    _ratio_ok(BYTES_PER_SAMPLE, measured)


@pytest.mark.parametrize("kind, sizes", [("multisine", (20_000, 80_000)), ("chirp", (20_000, 80_000)),
                                         ("prbs", (4_000, 16_000)), ("hysteresis", (4_000, 16_000))])
def test_experiment_estimate_per_sample_and_linear_growth(kind, sizes):
    from eapopt.identification.experiment import design_experiment

    def job(n):
        return design_experiment((0.5, 10.0), 1.0, n * 0.004, 0.004, kind)

    job(sizes[0])  # imports and first-call set-up outside the measurement
    small, large = (_peak(lambda n=n: job(n)) / n for n in sizes)
    assert large < 1.5 * small + 16  # bytes per sample do not grow with the record (a multisine held samples x lines)
    assert large <= BYTES_PER_SAMPLE


@pytest.mark.slow  # tracemalloc slows the fit's many small allocations to ~20 s
def test_fit_estimate_per_sample():
    from eapopt.identification.request import fit_memory_bytes

    m = ea.paper_model()
    rng = np.random.default_rng(3)
    u = rng.choice([-7.0, 7.0], size=12_000)
    y = m.simulate(u, rng.normal(0.0, 1e-3, u.size))
    t = np.arange(u.size) * m.Ts

    def job(n):
        return ea.fit(ea.IOData(t[:n], u[:n], y[:n]), structure="armax", orders=(2, 2, 2, 0), n_random=0)

    job(2000)  # CasADi's functions built once, outside the measurement
    measured = _marginal(job, (4_000, 12_000))
    est = (fit_memory_bytes(12_000, 7) - fit_memory_bytes(4_000, 7)) / 8_000
    _ratio_ok(est, measured)
