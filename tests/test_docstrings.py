"""Every public function documents every parameter, every public result class its fields (numpydoc).

The public API is ``eapopt.__all__`` (what ``import eapopt as ea`` gives); a docstring is parsed with
numpydoc's own parser, so a section it cannot read fails here as it would in the rendered docs.
"""

from __future__ import annotations

import dataclasses
import inspect
import re

import pytest
from numpydoc.docscrape import NumpyDocString

import eapopt


def _public_objects():
    seen = {}
    for name in eapopt.__all__:
        obj = getattr(eapopt, name)
        if inspect.ismodule(obj) or not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        if inspect.isclass(obj) and issubclass(obj, BaseException):
            continue
        seen.setdefault(f"{obj.__module__}.{obj.__qualname__}", obj)
    return seen


def _documented(doc, *sections):
    names = set()
    for section in sections:
        for p in doc[section]:
            names.update(n.strip().lstrip("*") for n in re.split(r"\s*,\s*", p.name))
    return names


def _undocumented(obj) -> list[str]:
    doc = NumpyDocString(inspect.getdoc(obj) or "")
    if inspect.isclass(obj):
        if dataclasses.is_dataclass(obj):
            wanted = [f.name for f in dataclasses.fields(obj) if not f.name.startswith("_")]
        else:
            wanted = [p for p in inspect.signature(obj).parameters if p not in ("self", "args", "kwargs")]
        return [w for w in wanted if w not in _documented(doc, "Attributes", "Parameters")]
    wanted = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
    return [w for w in wanted if w not in _documented(doc, "Parameters", "Other Parameters")]


PUBLIC = _public_objects()


def test_the_walk_finds_the_public_api():
    names = {k.rsplit(".", 1)[1] for k in PUBLIC}
    assert {"fit", "tune", "margins", "FitResult", "TuneResult", "PID", "chirp", "Problem"} <= names
    assert len(PUBLIC) > 50


@pytest.mark.parametrize("qualname", sorted(PUBLIC))
def test_every_parameter_and_field_is_documented(qualname):
    missing = _undocumented(PUBLIC[qualname])
    assert not missing, f"{qualname}: undocumented {missing}"


def test_the_checker_catches_a_missing_entry():
    def f(a, b):
        """Do something.

        Parameters
        ----------
        a : int
            The first.
        """

    @dataclasses.dataclass(frozen=True)
    class R:
        """A result.

        Attributes
        ----------
        x : float
        """

        x: float
        y: float

    assert _undocumented(f) == ["b"] and _undocumented(R) == ["y"]
