"""The settling NLPs kept between searches (eapopt.tuning.nlp_store)."""

import threading

import pytest

from eapopt.problem.problem_file import default_problem_path, load_problem
from eapopt.tuning import make_tuning_problem, tune
from eapopt.tuning.nlp_store import SETTLING_NLPS, NLPStore, SearchNLPs


def test_an_nlp_is_taken_out_while_in_use_and_the_store_is_bounded():
    store = NLPStore(size=2)
    a = store.for_problem({"plant": [1.0, 2.0]})
    assert a.pop("k") is None and a.pop("k", "none") == "none"
    a["k"] = "nlp"
    assert len(store) == 1 and a.pop("k") == "nlp" and a.pop("k") is None  # exclusive: gone while in use
    a["k"] = "nlp"
    b = store.for_problem({"plant": [1.0, 2.0]})  # an equal problem built again finds it
    c = store.for_problem({"plant": [1.0, 2.5]})
    assert c.pop("k") is None and b.pop("k") == "nlp"
    for i in range(3):
        c[i] = f"nlp{i}"
    assert len(store) == 2 and c.pop(0) is None and c.pop(2) == "nlp2"  # the oldest dropped


def test_a_problem_that_cannot_be_pickled_keeps_a_dict_of_its_own():
    store = NLPStore()
    own = store.for_problem({"lock": threading.Lock()})
    own["k"] = "nlp"
    assert isinstance(own, dict) and len(store) == 0


def test_a_search_holds_what_it_takes_and_builds_until_it_gives_them_back():
    store = NLPStore()
    view = store.for_problem({"plant": [1.0]})
    view["kept"] = "old"
    held = SearchNLPs(view)
    assert held.get_or_take("kept") == "old" and len(store) == 0  # out of the store during the search
    assert held.get_or_take("kept") == "old" and held.get_or_take("new") is None
    held["new"] = "built"
    held.release()
    assert len(held) == 0 and len(store) == 2
    again = SearchNLPs(store.for_problem({"plant": [1.0]}))
    assert again.get_or_take("new") == "built" and again.get_or_take("kept") == "old"
    local = SearchNLPs()  # no backing: nothing outlives the search
    local["k"] = "nlp"
    local.release()
    assert local.get_or_take("k") is None


@pytest.mark.slow
def test_a_second_tune_solves_on_the_first_ones_nlp_with_the_same_result():
    prob = load_problem(default_problem_path("paper-robust"))
    SETTLING_NLPS.clear()
    runs = []
    for _ in range(2):
        msgs: list[str] = []
        res = tune(prob, objective="settling", progress=msgs.append)
        runs.append((res, sum("NLP built" in m for m in msgs)))
    (first, built1), (second, built2) = runs
    assert built1 >= 1 and built2 == 0 and len(SETTLING_NLPS) >= 1
    assert second.objective_value == first.objective_value and second.design == first.design
    assert second.success and second.checks == first.checks
    tp = make_tuning_problem(prob, objective="settling")
    assert SETTLING_NLPS.for_problem(tp).problem == SETTLING_NLPS.for_problem(make_tuning_problem(prob, objective="settling")).problem
