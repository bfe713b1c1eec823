"""The differential evolution of the basin search (:func:`eapopt.tuning.basin.evolve`): the pull
of its trials, its box and its determinism, on constructed populations and analytic scores."""

from __future__ import annotations

import numpy as np

from eapopt.tuning.basin import CROSSOVER, F_WEIGHT, PBEST_SHARE, evolve


def _first_trials(Z, values, box, seed=0, **kw):
    """The population of the first generation's trials (scored by ``values`` at the start)."""
    batches = []

    def score(X):
        batches.append(np.array(X))
        return values if len(batches) == 1 else np.full(len(X), np.inf)

    evolve(score, Z, box, 1, np.random.default_rng(seed), **kw)
    return batches[1]


def _targets(share=PBEST_SHARE, n_pop=40, n=3, n_top=12, seed=0):
    """How many trials of the first generation head for each of ``n_top`` best members (in
    distinct places: distinct basins), the other members all at the origin.

    A trial of a member at 0 whose two difference members also sit at 0 is ``F target`` in
    its crossed coordinates and 0 in the others: its target is read off it.  (A difference
    between a best member and the origin can make the same trial with another target: rare,
    one trial in a few hundred.)"""
    box = np.array([[-10.0, 10.0]] * n)
    tops = np.random.default_rng(7).uniform(-8, 8, (n_top, n))
    Z = np.zeros((n_pop, n))
    Z[:n_top] = tops
    values = np.r_[np.arange(n_top, dtype=float), np.full(n_pop - n_top, 100.0)]
    T = _first_trials(Z, values, box, seed=seed, pbest_share=share)
    counts = np.zeros(n_top, int)
    for t in T[n_top:]:
        r = t != 0
        for j, p in enumerate(tops):
            if r.any() and np.allclose(t[r], F_WEIGHT * p[r]):
                counts[j] += 1
    return counts


def test_trials_are_pulled_towards_several_of_the_best_members_not_the_best_alone():
    """The trials' targets spread over the best fifth of the population: a pull towards the
    best member alone (current-to-best/1) would draw every trial into its basin."""
    n_best = round(PBEST_SHARE * 40)
    for seed in range(3):
        counts = _targets(seed=seed)
        assert np.count_nonzero(counts[:n_best]) >= 3
        assert counts[1:].sum() >= 0.5 * counts.sum() > 0  # most head for a member other than the best
        assert counts[n_best:].sum() <= 2  # beyond the best fifth: only the rare ambiguous trial


def test_a_share_of_one_member_is_the_pull_towards_the_best():
    """``pbest_share`` holding one member: current-to-best/1, every trial heads for the best
    member (the population that refines the leading basin)."""
    for seed in range(3):
        counts = _targets(share=1.0 / 40, seed=seed)
        assert counts[0] >= 10
        assert counts[1:].sum() <= 2


def test_evolution_is_deterministic_stays_in_its_box_and_never_loses_a_member():
    """A seeded evolution on a multimodal analytic score: the same result for the same seed,
    every member inside the box, and every member no worse than where it started (a trial
    replaces its parent only when it scores no worse)."""
    def rastrigin(X):
        return 10 * X.shape[1] + np.sum(X ** 2 - 10 * np.cos(2 * np.pi * X), axis=1)

    box = np.array([[-5.12, 5.12], [-2.0, 3.0], [0.5, 5.12]])
    Z0 = box[:, 0] + (box[:, 1] - box[:, 0]) * np.random.default_rng(3).random((24, 3))
    Z1, v1 = evolve(rastrigin, Z0, box, 25, np.random.default_rng(1))
    Z2, v2 = evolve(rastrigin, Z0, box, 25, np.random.default_rng(1))
    assert np.array_equal(Z1, Z2) and np.array_equal(v1, v2)
    assert np.all(Z1 >= box[:, 0]) and np.all(Z1 <= box[:, 1])
    assert np.all(v1 <= rastrigin(Z0))
    assert np.allclose(v1, rastrigin(Z1))
    assert v1.min() < rastrigin(Z0).min()
    assert 0 < CROSSOVER <= 1
