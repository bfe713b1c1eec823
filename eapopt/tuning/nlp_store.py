"""The settling NLPs a process has built, kept for the next search of the same problem.

Building a settling NLP (:class:`eapopt.tuning.nlp.LoopNLP`: the smooth loop unrolled over its
horizon, the envelope rows and their symbolic Jacobian) is the largest fixed cost of a tuning
that refines a start; its expressions depend only on the problem (plants, scenarios, bounds,
constraints), on which crossovers it tracks and on its horizons, not on the start.  A search
takes the NLPs of its problem from :data:`SETTLING_NLPS` (:meth:`NLPStore.for_problem`): a
second tuning of the same problem in the same process (an app's re-run, a study that tunes
again) solves on them instead of building them again, with the same numbers.

A search holds the NLPs it solves on in a :class:`SearchNLPs` (those it builds and those it
takes from the store) and gives them back when it ends: an NLP is out of the store while a
search may solve on it (its buffers are not shared between threads); the store holds at most :data:`NLP_STORE_SIZE` NLPs
(each holds its unrolled loop: tens of MB), the least recently given back dropped first.
"""

from __future__ import annotations

import hashlib
import pickle
import threading
from collections import OrderedDict
from typing import Any

__all__ = ["NLP_STORE_SIZE", "NLPStore", "ProblemNLPs", "SearchNLPs", "SETTLING_NLPS"]

#: NLPs a process keeps for later searches, at most.
NLP_STORE_SIZE = 4


class NLPStore:
    """NLPs by problem and key, bounded, with exclusive use (see the module docstring)."""

    def __init__(self, size: int = NLP_STORE_SIZE):
        self.size = int(size)
        self._nlps: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def for_problem(self, tp) -> "ProblemNLPs | dict":
        """The NLPs of ``tp`` (a :class:`~eapopt.tuning.tuning_problem.TuningProblem`, named by
        a digest of its pickled content: an equal problem built again finds them); a dict of
        its own for a problem that cannot be pickled (nothing kept)."""
        try:
            digest = hashlib.sha256(pickle.dumps(tp, protocol=pickle.HIGHEST_PROTOCOL)).hexdigest()
        except (pickle.PicklingError, TypeError, AttributeError):
            return {}
        return ProblemNLPs(self, digest)

    def take(self, key: tuple) -> Any:
        """The NLP under ``key``, removed from the store (None when there is none)."""
        with self._lock:
            return self._nlps.pop(key, None)

    def give(self, key: tuple, nlp: Any) -> None:
        """Keep ``nlp`` under ``key`` (the least recently given NLP dropped beyond :attr:`size`)."""
        with self._lock:
            self._nlps.pop(key, None)
            self._nlps[key] = nlp
            while len(self._nlps) > self.size:
                self._nlps.popitem(last=False)

    def clear(self) -> None:
        """Drop every NLP."""
        with self._lock:
            self._nlps.clear()

    def __len__(self) -> int:
        return len(self._nlps)


class ProblemNLPs:
    """One problem's view of an :class:`NLPStore`, used like the dict a search keeps its NLPs in:
    ``pop(key)`` takes one out, ``view[key] = nlp`` gives it back.

    Parameters
    ----------
    store : NLPStore
        The store.
    problem : str
        The digest naming the problem.
    """

    def __init__(self, store: NLPStore, problem: str):
        self.store, self.problem = store, problem

    def pop(self, key: tuple, default: Any = None) -> Any:
        """The NLP under ``key``, taken out of the store (``default`` when there is none)."""
        nlp = self.store.take((self.problem, key))
        return default if nlp is None else nlp

    def __setitem__(self, key: tuple, nlp: Any) -> None:
        self.store.give((self.problem, key), nlp)


class SearchNLPs(dict):
    """The NLPs one search solves on, by key: those it builds (``self[key] = nlp``) and those it
    takes from its problem's view of the store (:meth:`get_or_take`), all given back to that
    view by :meth:`release` when the search ends.

    Parameters
    ----------
    backing : ProblemNLPs or dict, optional
        The problem's NLPs kept between searches (None: nothing kept, a plain search-local dict).
    """

    def __init__(self, backing: "ProblemNLPs | dict | None" = None):
        super().__init__()
        self.backing = backing

    def get_or_take(self, key: tuple) -> Any:
        """The NLP under ``key``: this search's, else taken out of the backing (None when neither has one)."""
        nlp = self.get(key)
        if nlp is None and self.backing is not None:
            nlp = self.backing.pop(key, None)
            if nlp is not None:
                self[key] = nlp
        return nlp

    def release(self) -> None:
        """Give every NLP back to the backing (kept for the next search) and forget them here."""
        if self.backing is not None:
            for key, nlp in self.items():
                self.backing[key] = nlp
        self.clear()


#: The settling NLPs of this process.
SETTLING_NLPS = NLPStore()
