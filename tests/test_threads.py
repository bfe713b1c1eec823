"""One BLAS thread for a fit's small dense algebra (eapopt._util.threads)."""

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import threadpoolctl

from eapopt._util.threads import one_blas_thread


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


def test_one_blas_thread_holds_inside_and_is_undone_after(monkeypatch):
    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS loaded
    before = _blas_threads()
    assert before
    calls = []
    real = threadpoolctl.threadpool_limits

    def counted(*a, **k):
        calls.append(k)
        return real(*a, **k)

    monkeypatch.setattr(threadpoolctl, "threadpool_limits", counted)
    with one_blas_thread():
        assert all(n == 1 for n in _blas_threads())
        with one_blas_thread():  # an inner fit: the limit holds, the libraries are not looked up again
            assert all(n == 1 for n in _blas_threads())
        assert all(n == 1 for n in _blas_threads())
    assert len(calls) == 1 and _blas_threads() == before
    with one_blas_thread():  # the next outermost call limits again
        pass
    assert len(calls) == 2



def test_a_tune_solves_on_one_blas_thread():
    """``tune`` (every entry: the bound widening wraps the tuning) runs on one BLAS thread, as a
    fit does: its NLP solver's dense algebra (SLSQP on a few variables and a thousand rows) costs
    several times more in thread hand-offs, and the numbers would depend on the thread count."""
    from eapopt.tuning.widening import widens_bounds

    @dataclass(frozen=True)
    class Result:
        success: bool = True
        optimality: str = "proven"
        widenings: tuple = ()
        limiting_bounds: tuple = ()

    seen: list[int] = []

    def tune_once(*_args, **_options):
        seen.extend(_blas_threads())
        return Result()

    np.ones((2, 2)) @ np.ones((2, 2))
    before = _blas_threads()
    res = widens_bounds(tune_once)(SimpleNamespace(tuning=SimpleNamespace(widen_bounds=())))
    assert res.optimality == "proven" and seen and set(seen) == {1}
    assert _blas_threads() == before
