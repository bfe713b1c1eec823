"""PID laws and anti-windup schemes: the paper's eq. (4) and its named variants.

The law is written once, in :func:`pid_step`, using only arithmetic and the two
operations ``ops.clip`` and ``ops.where``; the numerical simulator calls it with
floats and :class:`NumpyOps`, the tuning NLP with CasADi symbols and a (smooth or
exact) CasADi ``ops``.  Nothing else in eapopt re-implements the controller.

The default law is the paper's eq. (4), exactly as ``docs/glossary.md`` states it::

    C(z) = Kp + Ki*Ts/(z-1) + (2*Kd/Ts)*(z-1)/(z+1)
    u[k]   = Kp*e[k] + I[k] + D[k]
    D[k]   = -D[k-1] + (2*Kd/Ts)*(e[k] - e[k-1])
    usat   = clip(u, u_min, u_max)
    I[k+1] = I[k] + Ts*(Ki*e[k] + Ka*(usat[k] - u[k]))       (back-calculation)

Options, each with its own name: a first-order derivative filter with time
constant ``Tf`` (bilinear transform of ``Kd s/(Tf s + 1)``; ``Tf = 0`` is eq. (4),
whose derivative has its pole at z = -1), set-point weights ``b`` (proportional)
and ``c`` (derivative), and the anti-windup schemes ``"none"``,
``"back-calculation"`` (the paper's, gain ``Ka``) and ``"clamping"`` (conditional
integration: the integrator stops while saturated and the error drives further
into saturation).
"""

from __future__ import annotations

import math
import os
from dataclasses import KW_ONLY, dataclass, fields
from pathlib import Path
from typing import Any, Mapping, NamedTuple

import numpy as np

from eapopt._util.double_range import check_coefficients
from eapopt._util.files import atomic_write_json, read_json_file
from eapopt.data.offsets import offsets_dict, operating_pair
from eapopt.errors import DesignError, EapoptError
from eapopt.models.hysteresis import PIOperator

__all__ = [
    "LAWS",
    "DESIGN_FORMAT",
    "ANTIWINDUP_SCHEMES",
    "PID",
    "LawCoefficients",
    "ControllerState",
    "NumpyOps",
    "controller_coefficients",
    "controller_polynomials",
    "law_coefficients",
    "pid_step",
    "load_design",
    "save_design",
    "design_units_of",
    "design_metrics_of",
    "design_from_dict",
    "as_pid",
]

LAWS = ("paper-eq4",)
#: The design JSON's format: 2 states ``u_min``/``u_max`` absolute; a file without ``format`` is
#: format 1, whose ``u_min``/``u_max`` are the deviations from the operating point's ``u0``.
DESIGN_FORMAT = 2
ANTIWINDUP_SCHEMES = ("back-calculation", "none", "clamping")


def _number(pid: Any, field_name: str, *, finite: bool) -> float:
    """``pid.<field_name>`` as a float: a number, finite (gains) or not NaN (drive limits)."""
    v = getattr(pid, field_name)
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise DesignError(f"PID {field_name} must be a number, got {v!r}") from None
    if finite and not math.isfinite(x):
        raise DesignError(f"PID {field_name} must be finite, got {x}")
    if math.isnan(x):
        raise DesignError(f"PID {field_name} is NaN")
    return x


@dataclass(frozen=True)
class PID:
    """A digital PID with saturation and anti-windup (a design: plain frozen values).

    Parameters
    ----------
    Kp : float
        Proportional gain (input unit per output unit: V/mm for the paper's plant).
    Ki : float
        Integral gain (input per output unit per second).
    Kd : float
        Derivative gain (input unit seconds per output unit).
    Ka : float
        Back-calculation anti-windup gain (1/s in this law: it multiplies
        ``usat - u`` inside ``Ts*(...)``; the paper prints "mm/V").
    Ts : float
        Sampling period (s); keyword-only and required (the plant's, never a default).
    u_min, u_max : float
        Drive limits (input unit); infinite for no saturation.
    law : str
        ``"paper-eq4"``.
    antiwindup : {"back-calculation", "none", "clamping"}
    Tf : float
        Derivative filter time constant (s); 0 is eq. (4).
    b, c : float
        Set-point weights of the proportional and derivative terms (1 is eq. (4)).
    method : str
        Where the design came from ("paper", "tuned", "hand", ...).
    name : str
        A label for tables and plots.
    offsets : (float, float)
        The operating point ``(u0, y0)`` of the plant the design is for, in absolute input and
        output units: the law acts on deviations (``u_min``, ``u_max`` are deviations from ``u0``),
        a board applies ``u0 + usat`` and feeds back ``y - y0`` (:func:`eapopt.export_c`).
        ``(0, 0)`` for a plant about the origin.
    compensator : PIOperator, optional
        The hysteresis ``Gamma`` whose closed-form inverse the design places between the law and
        the drive (:mod:`eapopt.loop.compensation`); ``None`` for a linear design.
    """

    Kp: float
    Ki: float
    Kd: float
    Ka: float = 0.0
    _: KW_ONLY
    Ts: float
    u_min: float = -math.inf
    u_max: float = math.inf
    law: str = "paper-eq4"
    antiwindup: str = "back-calculation"
    Tf: float = 0.0
    b: float = 1.0
    c: float = 1.0
    method: str = "hand"
    name: str = ""
    offsets: tuple[float, float] = (0.0, 0.0)
    compensator: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "offsets", operating_pair(self.offsets, "design offsets", DesignError))
        if self.compensator is not None and not isinstance(self.compensator, PIOperator):
            raise DesignError("a design's compensator must be a PIOperator (the hysteresis it inverts), "
                              f"got {type(self.compensator).__name__}")
        for f in ("Kp", "Ki", "Kd", "Ka", "Ts", "Tf", "b", "c"):
            object.__setattr__(self, f, _number(self, f, finite=True))
        for f in ("u_min", "u_max"):
            object.__setattr__(self, f, _number(self, f, finite=False))
        if self.Ts <= 0:
            raise DesignError(f"PID Ts must be positive, got {self.Ts}")
        if not self.u_min < self.u_max:
            raise DesignError(f"u_min ({self.u_min:g}) must be below u_max ({self.u_max:g})")
        if self.Tf < 0:
            raise DesignError(f"derivative filter Tf must be >= 0, got {self.Tf}")
        if self.law not in LAWS:
            raise DesignError(f"unknown control law {self.law!r}; use one of {', '.join(LAWS)}")
        if self.antiwindup not in ANTIWINDUP_SCHEMES:
            raise DesignError(
                f"unknown anti-windup scheme {self.antiwindup!r}; use one of {', '.join(ANTIWINDUP_SCHEMES)}"
            )
        if self.Ka < 0:
            raise DesignError(f"anti-windup gain Ka must be >= 0, got {self.Ka}")
        check_coefficients((("Kp", self.Kp), ("Ki*Ts", self.Ki * self.Ts), ("2*Kd/Ts", 2.0 * self.Kd / self.Ts),
                            ("Ka*Ts", self.Ka * self.Ts)), DesignError, "PID")

    # ------------------------------------------------------------ helpers
    @property
    def label(self) -> str:
        """Name for tables: ``name`` or the method."""
        return self.name or self.method

    @property
    def absolute_limits(self) -> tuple[float, float]:
        """The drive limits in absolute input units (``u0 + u_min``, ``u0 + u_max``)."""
        return (self.offsets[0] + self.u_min, self.offsets[0] + self.u_max)

    @property
    def saturates(self) -> bool:
        """True when the drive limits are finite."""
        return math.isfinite(self.u_min) or math.isfinite(self.u_max)

    def replace(self, **changes: Any) -> "PID":
        """A copy with some fields replaced (validated again)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        kw.update(changes)
        return PID(**kw)

    def unsaturated(self) -> "PID":
        """The same gains with no drive limit."""
        return self.replace(u_min=-math.inf, u_max=math.inf)

    # ------------------------------------------------------ transfer function
    def tf_num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear C(z) (from e to u, no saturation) in descending powers of z.

        ``Kp + Ki Ts/(z-1) + beta (z-1)/(z-alpha)`` with the derivative filter pole
        ``alpha = (2Tf-Ts)/(2Tf+Ts)`` (``-1`` for eq. (4)) and ``beta = 2Kd/(2Tf+Ts)``.
        """
        co = law_coefficients(self)
        num, den = controller_coefficients(co, minimal=co.beta == 0.0)  # no derivative: first order
        return np.array(num, dtype=float), np.array(den, dtype=float)

    def to_tf(self):
        """C(z) as a discrete ``control.TransferFunction``."""
        import control as ct

        num, den = self.tf_num_den()
        return ct.tf(num, den, self.Ts)

    def to_control(self):
        """C(z), the linear law from the error ``e = r - ym`` to ``u`` (no saturation), as a discrete
        python-control ``TransferFunction`` (dt = Ts): exactly eq. (4),
        ``Kp + Ki Ts/(z-1) + (2Kd/Ts)(z-1)/(z+1)``, or the filtered law when ``Tf > 0``
        (:meth:`tf_num_den`).  The set-point weights ``b``, ``c`` act on the reference only
        and are not part of C(z); the anti-windup acts only in saturation."""
        return self.to_tf()

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """The gains and law part of the design JSON (``docs/user-guide.md``, "File formats"), format
        :data:`DESIGN_FORMAT`: ``u_min``, ``u_max`` are the absolute drive limits (``u0 +`` the law's
        limits on the deviation), ``offsets`` the operating point."""
        lo, hi = self.absolute_limits
        return {
            "kind": "eapopt.design",
            "format": DESIGN_FORMAT,
            "method": self.method,
            "name": self.name,
            "Ts": self.Ts,
            "Kp": self.Kp,
            "Ki": self.Ki,
            "Kd": self.Kd,
            "Ka": self.Ka,
            "u_min": lo,
            "u_max": hi,
            "law": self.law,
            "antiwindup": self.antiwindup,
            "Tf": self.Tf,
            "b": self.b,
            "c": self.c,
            "offsets": offsets_dict(self.offsets),
            **({} if self.compensator is None else {"compensator": self.compensator.to_dict()}),
        }


class LawCoefficients(NamedTuple):
    """The numbers one step of the law needs (floats or CasADi symbols)."""

    kp: Any
    ki_ts: Any  # Ki*Ts
    ka_ts: Any  # Ka*Ts
    alpha: Any  # derivative pole; -1 for eq. (4)
    beta: Any  # derivative gain 2*Kd/(2*Tf + Ts)
    b: Any
    c: Any


class ControllerState(NamedTuple):
    """Controller memory between samples: integrator, derivative term, last derivative error."""

    integ: Any
    deriv: Any
    ed_prev: Any


def law_coefficients(pid: PID, Kp=None, Ki=None, Kd=None, Ka=None, Tf=None, b=None, c=None) -> LawCoefficients:
    """Coefficients of :func:`pid_step` for ``pid``; keyword values override (e.g. symbols)."""
    Kp = pid.Kp if Kp is None else Kp
    Ki = pid.Ki if Ki is None else Ki
    Kd = pid.Kd if Kd is None else Kd
    Ka = pid.Ka if Ka is None else Ka
    Tf = pid.Tf if Tf is None else Tf
    b = pid.b if b is None else b
    c = pid.c if c is None else c
    Ts = pid.Ts
    ka = Ka if pid.antiwindup == "back-calculation" else 0.0
    return LawCoefficients(
        kp=Kp,
        ki_ts=Ki * Ts,
        ka_ts=ka * Ts,
        alpha=(2.0 * Tf - Ts) / (2.0 * Tf + Ts),
        beta=2.0 * Kd / (2.0 * Tf + Ts),
        b=b,
        c=c,
    )


def controller_coefficients(co: LawCoefficients, minimal: bool = False) -> tuple[list, list]:
    """Numerator and denominator coefficients of the linear C(z), descending, for any
    backend (floats, numpy arrays of many designs, CasADi symbols): the one formula.

    ``C = Kp + Ki Ts/(z-1) + beta (z-1)/(z-alpha)`` over the common denominator
    ``(z - 1)(z - alpha)``; ``minimal=True`` gives the first-order form
    ``(Kp z + Ki Ts - Kp) / (z - 1)``, exact when there is no derivative (``beta = 0``:
    the factor ``(z - alpha)`` cancels).
    """
    if minimal:
        return [co.kp, co.ki_ts - co.kp], [1.0, -1.0]
    a = co.alpha
    return ([co.kp + co.beta, -(1.0 + a) * co.kp + co.ki_ts - 2.0 * co.beta, a * co.kp - a * co.ki_ts + co.beta],
            [1.0, -(1.0 + a), a])


def controller_polynomials(co: LawCoefficients) -> tuple[np.ndarray, np.ndarray]:
    """:func:`controller_coefficients` for arrays of designs, 3 coefficients each.

    Without derivative (``beta = 0``) the factor ``(z - alpha)`` that numerator and
    denominator would share is replaced by ``z``: the same C(z), and no spurious
    closed-loop root at ``alpha`` (``-1`` for eq. (4), on the unit circle).  The
    coefficients may be arrays of shape ``(m,)`` (many designs at once); the results
    then have shape ``(m, 3)``.
    """
    kp, ki_ts, beta, a = np.broadcast_arrays(*(np.asarray(v, float) for v in (co.kp, co.ki_ts, co.beta, co.alpha)))
    arrays = co._replace(kp=kp, ki_ts=ki_ts, beta=beta, alpha=a)
    zero = np.zeros_like(kp)

    def stack(coeffs):
        return np.stack([np.broadcast_to(np.asarray(c, float), kp.shape) for c in coeffs], axis=-1)

    (num, den), (num1, den1) = controller_coefficients(arrays), controller_coefficients(arrays, minimal=True)
    no_d = (beta == 0.0)[..., None]
    num = np.where(no_d, stack(num1 + [zero]), stack(num))
    den = np.where(no_d, stack(den1 + [zero]), stack(den))
    return num, den


class NumpyOps:
    """Scalar float operations for :func:`pid_step` (the exact clip)."""

    @staticmethod
    def clip(x, lo, hi):
        return min(max(x, lo), hi)

    @staticmethod
    def where(cond, a, b):
        return a if cond else b


def pid_step(
    co: LawCoefficients,
    state: ControllerState,
    r,
    y_free,
    b0,
    u_min,
    u_max,
    antiwindup: str = "back-calculation",
    ops=NumpyOps,
):
    """One sample of the law, with the algebraic loop solved exactly.

    The measurement is affine in this sample's applied input,
    ``ym = y_free + b0*usat`` (``b0`` is the plant's direct feedthrough, 0 when the
    loop has a delay).  With ``g = kp + beta`` the law reads ``u = c_u - g*b0*usat``,
    where ``c_u`` collects everything known before ``usat`` (``y_free`` included), so
    ``u + g*b0*sat(u) = c_u``.  For ``1 + g*b0 > 0`` the left side is strictly
    increasing in ``u``, so the unique solution is::

        u_lin = c_u / (1 + g*b0)
        usat  = clip(u_lin, u_min, u_max)
        u     = c_u - g*b0*usat

    (if ``u_lin`` lies inside the limits, ``u = u_lin``; if above, ``sat(u) = u_max``
    and ``u >= u_max``, and symmetrically below.)

    Returns
    -------
    u, usat, ym, new_state : the unsaturated and applied input, the measurement,
        and the controller state for the next sample.
    """
    integ, deriv, ed_prev = state
    g = co.kp + co.beta
    c_u = co.kp * (co.b * r - y_free) + integ + co.alpha * deriv + co.beta * (co.c * r - y_free - ed_prev)
    u_lin = c_u / (1.0 + g * b0)
    usat = ops.clip(u_lin, u_min, u_max)
    ym = y_free + b0 * usat
    u = c_u - g * b0 * usat
    e = r - ym
    ed = co.c * r - ym
    new_deriv = co.alpha * deriv + co.beta * (ed - ed_prev)
    inc = co.ki_ts * e
    if antiwindup == "back-calculation":
        new_integ = integ + inc + co.ka_ts * (usat - u)
    elif antiwindup == "none":
        new_integ = integ + inc
    elif antiwindup == "clamping":
        pushing = ops.where(u > u_max, inc > 0, ops.where(u < u_min, inc < 0, False))
        new_integ = integ + ops.where(pushing, 0.0 * inc, inc)
    else:  # pragma: no cover - PID validates the name
        raise DesignError(f"unknown anti-windup scheme {antiwindup!r}")
    return u, usat, ym, ControllerState(new_integ, new_deriv, ed)


def as_pid(obj: Any) -> PID:
    """The :class:`PID` of a design, of a result that carries one, or of a design file.

    Parameters
    ----------
    obj : PID, result or path
        A :class:`PID`; any result with a ``.design`` or ``.pid`` that is one (a
        ``TuneResult``, a ``PaperDesign``, a ``ConvexDesignResult``); or the path of a
        design JSON (:func:`load_design`).

    Raises
    ------
    DesignError
        Anything else, or a design file that cannot be read.
    """
    if isinstance(obj, PID):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return load_design(obj)
    for attr in ("design", "pid"):
        d = getattr(obj, attr, None)
        if isinstance(d, PID):
            return d
    raise DesignError(f"expected a PID design, a result with .design, or a design file, got a {type(obj).__name__}")


# ------------------------------------------------------------- design files
_DESIGN_FIELDS = {f.name for f in fields(PID)}
_DESIGN_EXTRA = {"kind", "format", "drive_limits", "margins", "metrics", "solver", "notes", "verified", "paper", "bounds_active",
                 "constraints", "objective", "problem", "model", "kc", "pd1", "pd2", "target", "units", "tradeoff"}


def design_from_dict(d: Mapping[str, Any], *, where: str = "design") -> PID:
    """Build a :class:`PID` from the design JSON (``docs/user-guide.md``, "File formats").

    Raises
    ------
    DesignError
        Not a design (``kind``), missing gains, unknown fields, bad values.
    """
    if not isinstance(d, Mapping):
        raise DesignError(f"{where}: a design must be a JSON object")
    if d.get("kind") != "eapopt.design":
        raise DesignError(f"{where}: not an eapopt design file (kind={d.get('kind')!r})")
    missing = [k for k in ("Ts", "Kp", "Ki", "Kd") if k not in d]
    if missing:
        raise DesignError(f"{where}: missing field(s) {', '.join(missing)}")
    unknown = sorted(set(d) - _DESIGN_FIELDS - _DESIGN_EXTRA)
    if unknown:
        raise DesignError(f"{where}: unknown field(s) {', '.join(unknown)}")
    fmt = _design_format(d, where)
    kw = {k: d[k] for k in _DESIGN_FIELDS if k in d}
    for lim in ("u_min", "u_max"):
        if kw.get(lim) is None:
            kw.pop(lim, None)
    if fmt >= 2 and "offsets" in kw:  # absolute limits: the law's are their deviations from u0
        u0 = operating_pair(kw["offsets"], f"{where}: design offsets", DesignError)[0]
        for lim in ("u_min", "u_max"):
            if lim in kw:
                kw[lim] = _number_of(kw[lim], lim, where) - u0
    if kw.get("compensator") is not None:
        kw["compensator"] = _compensator_from_dict(kw["compensator"], where)
    try:
        return PID(**kw)
    except DesignError as exc:
        raise DesignError(f"{where}: {exc}") from None


def _design_format(d: Mapping[str, Any], where: str) -> int:
    """The ``format`` of a design JSON (1 without one); a newer format than :data:`DESIGN_FORMAT` is refused."""
    fmt = d.get("format", 1)
    if isinstance(fmt, bool) or not isinstance(fmt, int) or fmt < 1:
        raise DesignError(f"{where}: format must be a whole number >= 1, got {fmt!r}")
    if fmt > DESIGN_FORMAT:
        raise DesignError(f"{where}: design format {fmt} is newer than this eapopt reads ({DESIGN_FORMAT}): "
                          "upgrade eapopt")
    return fmt


def _number_of(v: Any, name: str, where: str) -> float:
    """A drive limit of a design JSON as a float (``"inf"``/``"-inf"`` allowed)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        raise DesignError(f"{where}: PID {name} must be a number, got {v!r}") from None


def _compensator_from_dict(c: Any, where: str):
    """The :class:`PIOperator` of a design JSON's ``compensator`` object."""
    if not isinstance(c, Mapping):
        raise DesignError(f"{where}: 'compensator' must be an object with thresholds and weights")
    if c.get("operator", "prandtl-ishlinskii") != "prandtl-ishlinskii":
        raise DesignError(f"{where}: unknown compensator operator {c.get('operator')!r} (use 'prandtl-ishlinskii')")
    unknown = sorted(set(c) - {"operator", "thresholds", "weights"})
    if unknown or "thresholds" not in c or "weights" not in c:
        raise DesignError(f"{where}: 'compensator' takes exactly operator, thresholds and weights"
                          + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
    try:
        return PIOperator(c["thresholds"], c["weights"])
    except EapoptError as exc:
        raise DesignError(f"{where}: compensator: {exc}") from None


def design_units_of(path: str | os.PathLike) -> tuple[str, str]:
    """``(input unit, output unit)`` of a design JSON's ``units`` field (``("", "")`` without one)."""
    from eapopt.data.units import units_from

    d, p = read_json_file(path, DesignError, "design")
    try:
        return units_from(d.get("units") if isinstance(d, Mapping) else None, str(p))
    except EapoptError as exc:
        raise DesignError(str(exc)) from None


def design_metrics_of(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """The ``metrics`` of a design JSON, per scenario, in today's key names (a file written with
    the former ``effort_Vs``/``peak_u_V`` gives them as ``effort``/``peak_u``); ``{}`` without any.

    Parameters
    ----------
    path : str or path-like
        The design JSON.

    Raises
    ------
    DesignError
        The file cannot be read, or its ``metrics`` is not a table of tables.
    """
    from eapopt.loop.metrics import current_metric_keys

    d, p = read_json_file(path, DesignError, "design")
    m = d.get("metrics") if isinstance(d, Mapping) else None
    if m is None:
        return {}
    if not isinstance(m, Mapping) or not all(isinstance(v, Mapping) for v in m.values()):
        raise DesignError(f"{p}: metrics must map each scenario to its metrics")
    return {str(k): current_metric_keys(dict(v)) for k, v in m.items()}


def load_design(path: str | os.PathLike) -> PID:
    """Read a design JSON file (as written by ``eapopt design|tune --out``).

    Parameters
    ----------
    path : str or path-like
        The design JSON file.

    Returns
    -------
    PID

    Raises
    ------
    DesignError
        Missing file, invalid JSON or gains that are not a design's.
    """
    d, p = read_json_file(path, DesignError, "design")
    return design_from_dict(d, where=str(p))


def design_record(
    pid: PID,
    *,
    margins: Mapping[str, Any] | None = None,
    metrics: Mapping[str, Any] | None = None,
    solver: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
    units: tuple[str, str] | None = None,
) -> dict[str, Any]:
    """The design JSON (``docs/user-guide.md``, "File formats") as a dict: what :func:`save_design` writes.

    ``units`` (the plant's input and output units) adds the ``units`` field: those two, the
    gains' units and the metrics' (``effort`` in input-unit seconds, ``peak_u`` in the
    input unit), see :func:`eapopt.data.units.design_units`.

    Parameters
    ----------
    pid : PID
        The design.
    path : str or path-like
        The JSON file.
    margins : mapping, optional
        Its verified margins (``Margins.to_dict()``).
    metrics : mapping, optional
        Scenario -> metrics of the verified simulation.
    solver : mapping, optional
        How the design was found (solver, status, time).
    extra : mapping, optional
        More top-level fields (JSON-serialisable).
    units : (str, str), optional
        The plant's input and output units.

    Returns
    -------
    Path
        The file written.
    """
    from eapopt.data.units import design_units

    d = pid.to_dict()
    if units is not None:
        d["units"] = design_units(*units)
    if margins is not None:
        d["margins"] = dict(margins)
    if metrics is not None:
        d["metrics"] = dict(metrics)
    if solver is not None:
        d["solver"] = dict(solver)
    if extra:
        d.update(extra)
    return d


def save_design(
    pid: PID,
    path: str | os.PathLike,
    *,
    margins: Mapping[str, Any] | None = None,
    metrics: Mapping[str, Any] | None = None,
    solver: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
    units: tuple[str, str] | None = None,
) -> Path:
    """Write the design JSON (``docs/user-guide.md``, "File formats") atomically.

    The fields are :func:`design_record`'s: ``units`` (the plant's input and output units)
    adds the ``units`` field: those two, the gains' units and the metrics' (``effort`` in
    input-unit seconds, ``peak_u`` in the input unit), see :func:`eapopt.data.units.design_units`.

    Parameters
    ----------
    pid : PID
        The design.
    path : str or path
        The JSON file to write.
    margins, metrics, solver : dict, optional
        The ``margins``, ``metrics`` and ``solver`` sections.
    extra : dict, optional
        More top-level fields.
    units : (str, str), optional
        The plant's input and output units.
    """
    return atomic_write_json(path, design_record(pid, margins=margins, metrics=metrics, solver=solver,
                                                 extra=extra, units=units))
