"""One BLAS thread for a fit's small dense algebra (eapopt._util.threads)."""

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
