"""Model orders in MATLAB's per-structure form, parameter names and pulse lengths.

=========  ===========================  =========================
structure  tuple                        model
=========  ===========================  =========================
``ar``     ``(na,)``                    A y = e
``arx``    ``(na, nb, nk)``             A y = q^-nk B u + e
``armax``  ``(na, nb, nc, nk)``         A y = q^-nk B u + C e
``oe``     ``(nb, nf, nk)``             y = q^-nk B/F u + e
``bj``     ``(nb, nc, nd, nf, nk)``     y = q^-nk B/F u + C/D e
=========  ===========================  =========================

``nb`` counts B coefficients (``B = [b0, ..., b_{nb-1}]`` multiplies ``u(t-nk)``);
``nk = 0`` is direct feedthrough.  A dict with exactly these keys is accepted too.
The structure is never guessed from a tuple's length.
"""

from __future__ import annotations

from typing import Mapping, Sequence

from eapopt.errors import IdentificationError
from eapopt.identification.pem import PredictorSpec

__all__ = ["ORDER_FORMS", "DEFAULT_ORDERS", "parse_orders", "named_orders", "param_names", "pulse_lengths"]

#: Meaning of the orders tuple for each structure (MATLAB's convention).
ORDER_FORMS: Mapping[str, tuple[str, ...]] = {
    "ar": ("na",),
    "arx": ("na", "nb", "nk"),
    "armax": ("na", "nb", "nc", "nk"),
    "oe": ("nb", "nf", "nk"),
    "bj": ("nb", "nc", "nd", "nf", "nk"),
}
#: Orders used when none are given (the paper's 3rd-order model, nk = 0).
DEFAULT_ORDERS: Mapping[str, tuple[int, ...]] = {
    "ar": (3,),
    "arx": (3, 3, 0),
    "armax": (3, 3, 3, 0),
    "oe": (3, 3, 0),
    "bj": (3, 2, 2, 3, 0),
}
_PARAM_LETTERS = {"A": "a", "B": "b", "C": "c", "D": "d", "F": "f"}


def parse_orders(structure: str, orders: Sequence[int] | Mapping[str, int] | None) -> dict[str, int]:
    """Validate ``orders`` against the named structure -> dict na, nb, nc, nd, nf, nk.

    Parameters
    ----------
    structure : {"ar", "arx", "armax", "oe", "bj"}
    orders : tuple, dict or None
        In the structure's form (see the module docstring); None gives
        :data:`DEFAULT_ORDERS`.

    Returns
    -------
    dict
        All six orders (zero for the polynomials the structure does not have).

    Raises
    ------
    IdentificationError
        Unknown structure, wrong tuple length or keys (naming the expected form),
        negative or non-integer orders, ``nb < 1`` for structures with an input.
    """
    s = str(structure).lower()
    if s not in ORDER_FORMS:
        raise IdentificationError(f"unknown model structure {structure!r}; use one of {', '.join(ORDER_FORMS)}")
    form = ORDER_FORMS[s]
    expect = f"{s} orders are ({', '.join(form)})"
    vals = _order_values(form, DEFAULT_ORDERS[s] if orders is None else orders, expect)
    out = {"na": 0, "nb": 0, "nc": 0, "nd": 0, "nf": 0, "nk": 0}
    for k, v in zip(form, vals):
        try:
            iv = int(v)
        except (TypeError, ValueError):
            raise IdentificationError(f"{expect}; {k}={v!r} is not an integer") from None
        if iv != v or iv < 0:
            raise IdentificationError(f"{expect}; {k}={v!r} must be a non-negative integer")
        out[k] = iv
    if s != "ar" and out["nb"] < 1:
        raise IdentificationError(f"{expect}; nb must be >= 1 (number of B coefficients), got {out['nb']}")
    if s == "ar" and out["na"] < 1:
        raise IdentificationError(f"{expect}; na must be >= 1, got {out['na']}")
    return out


def _order_values(form: tuple[str, ...], orders, expect: str) -> list:
    """The order values in ``form``'s sequence, from a dict or a sequence of the right length."""
    if isinstance(orders, Mapping):
        keys = set(orders)
        if keys != set(form):
            missing = [k for k in form if k not in keys]
            extra = sorted(keys - set(form))
            what = []
            if missing:
                what.append("missing " + ", ".join(missing))
            if extra:
                what.append("unexpected " + ", ".join(extra))
            raise IdentificationError(f"{expect}; got a dict with {'; '.join(what)}")
        return [orders[k] for k in form]
    try:
        vals = list(orders)
    except TypeError:
        raise IdentificationError(f"{expect}; got {orders!r}") from None
    if len(vals) != len(form):
        raise IdentificationError(f"{expect} ({len(form)} numbers); got {len(vals)}: {tuple(vals)}")
    return vals


def named_orders(structure: str, o: Mapping[str, int]) -> dict[str, int]:
    """The orders of ``structure``'s form only, in its sequence (``FitResult.orders``)."""
    return {k: int(o[k]) for k in ORDER_FORMS[structure]}


def param_names(spec: PredictorSpec) -> tuple[str, ...]:
    """Names of theta's entries: a1.., b0.., c1.., d1.., f1.."""
    names = []
    for P, n in (("A", spec.na), ("B", spec.nb), ("C", spec.nc), ("D", spec.nd), ("F", spec.nf)):
        first = 0 if P == "B" else 1
        names += [f"{_PARAM_LETTERS[P]}{i}" for i in range(first, first + n)]
    return tuple(names)


def pulse_lengths(structure: str, o: Mapping[str, int], initial: str) -> tuple[int, int]:
    """Initial-condition pulses ``(n_pe, n_pw)`` of :class:`~.pem.PredictorSpec` (0, 0 at rest)."""
    if initial == "zero":
        return 0, 0
    uh = o["nk"] + o["nb"] - 1 if o["nb"] else 0
    if structure in ("oe", "bj"):
        return max(o["nc"], o["nd"]), max(o["nf"], uh)
    return max(o["na"], uh, o["nc"], o["nd"]), 0
