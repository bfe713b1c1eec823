"""The options of fit in groups: the same fit from FitOptions, from a mapping and from flat keywords."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from scipy.signal import lfilter

import eapopt as ea
from eapopt.errors import IdentificationError
from eapopt.identification import (
    CriterionOptions,
    DiagnosticOptions,
    FitOptions,
    SelectionOptions,
    SolverOptions,
    StartOptions,
    fit,
    select_order,
)
from eapopt.identification.options import FLAT_NAMES


@pytest.fixture(scope="module")
def oe_data():
    rng = np.random.default_rng(11)
    u = np.sign(rng.standard_normal(1500))
    y = lfilter([0.0, 0.5, 0.3], [1.0, -1.5, 0.7], u) + 0.05 * rng.standard_normal(1500)
    return ea.IOData(t=np.arange(1500) * 0.01, u=u, y=y)


def test_every_field_has_one_flat_keyword_and_the_defaults_are_fits():
    opts = FitOptions()
    groups = {g: getattr(opts, g) for g in ("criterion", "starts", "solver", "selection", "diagnostics")}
    fields = {(g, f) for g, o in groups.items() for f in o.__dataclass_fields__}
    assert set(FLAT_NAMES.values()) == fields and len(FLAT_NAMES) == len(fields)
    assert opts.flat() == dict(focus="prediction", initial="zero", offsets="auto", bounds=None, dc_gain_prior=None,
                               starts="auto", n_random="auto", seed=0, max_iter=200, rank="principle", alpha=0.05,
                               check_excitation=True, horizon=10, diagnostics=True, keep_signals=True)
    assert FitOptions().replace(**opts.flat()) == opts and opts.changed() == {}
    assert "options" in inspect.signature(fit).parameters


def test_grouped_mapping_and_flat_keywords_give_the_same_fit(oe_data):
    grouped = FitOptions(criterion=CriterionOptions(initial="estimate"),
                         starts=StartOptions(strategies=("arx", "iv"), n_random=1, seed=4),
                         solver=SolverOptions(max_iter=40), selection=SelectionOptions(alpha=0.01),
                         diagnostics=DiagnosticOptions(horizon=5, keep_signals=False))
    assert grouped.changed() == dict(initial="estimate", starts=("arx", "iv"), n_random=1, seed=4, max_iter=40,
                                     alpha=0.01, horizon=5, keep_signals=False)
    a = fit(oe_data, "oe", (2, 2, 1), options=grouped)
    b = fit(oe_data, "oe", (2, 2, 1), options=grouped.changed())
    c = fit(oe_data, "oe", (2, 2, 1), **grouped.changed())
    for r in (b, c):
        np.testing.assert_array_equal(r.theta, a.theta)
        assert [k.start for k in r.candidates] == [k.start for k in a.candidates]
    assert [k.start for k in a.candidates][-1] == "random1" and a.signals == ()
    assert a.validation == () and a.initial == "estimate"
    np.testing.assert_allclose(a.model.F, [1.0, -1.5, 0.7], atol=0.02)


def test_a_flat_keyword_replaces_the_field_of_options(oe_data):
    base = FitOptions(solver=SolverOptions(max_iter=1), starts=StartOptions(strategies=("arx",), n_random=0))
    short = fit(oe_data, "oe", (2, 2, 1), options=base)
    long = fit(oe_data, "oe", (2, 2, 1), options=base, max_iter=100)
    assert not short.solver.success and short.solver.iterations == 1
    assert long.solver.success and long.loss < short.loss


def test_bad_options_are_one_line_errors(oe_data):
    with pytest.raises(IdentificationError, match="unknown fit option 'max_iters'"):
        fit(oe_data, "oe", (2, 2, 1), max_iters=3)
    with pytest.raises(IdentificationError, match="FitOptions.solver must be a SolverOptions"):
        FitOptions(solver=StartOptions())
    with pytest.raises(IdentificationError, match="must be a FitOptions or a mapping"):
        fit(oe_data, "oe", (2, 2, 1), options=3)
    with pytest.raises(IdentificationError, match="alpha"):
        fit(oe_data, "oe", (2, 2, 1), options=FitOptions(selection=SelectionOptions(alpha=2.0)))


def test_order_selection_takes_the_options(oe_data):
    opts = FitOptions(starts=StartOptions(strategies=("arx",), n_random=0))
    sel = select_order(oe_data, grid=[("oe", (2, 2, 1)), ("oe", (1, 1, 1))], progress=False, options=opts)
    assert sel.best.orders == (2, 2, 1)
    with pytest.raises(IdentificationError, match="unknown fit option"):
        select_order(oe_data, grid=[("oe", (2, 2, 1))], progress=False, nope=1)


def test_the_option_classes_are_public():
    for name in ("FitOptions", "CriterionOptions", "StartOptions", "SolverOptions", "SelectionOptions",
                 "DiagnosticOptions"):
        assert getattr(ea, name) is getattr(ea.identification, name)


def test_changed_takes_starts_given_as_arrays():
    th = np.array([0.5, 0.3, -1.5, 0.7])
    ch = FitOptions().replace(starts=th, seed=2).changed()
    assert set(ch) == {"starts", "seed"} and ch["starts"] is th
