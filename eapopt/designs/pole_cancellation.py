"""The paper's pole-cancellation PID design (eqs. (4)-(5), Table 2).

The paper writes the controller in two forms and matches them:

    eq. (4):  C(z) = [(Kp + 2Kd/Ts) z^2 + (Ki Ts - 4Kd/Ts) z + (-Kp + Ki Ts + 2Kd/Ts)] / (z^2 - 1)
    eq. (5):  C(z) = kc (z - pd1)(z - pd2) / (z^2 - 1)

Equating the numerator coefficients gives three linear equations whose solution is

    Ki = kc (1 - pd1)(1 - pd2) / (2 Ts)
    Kd = kc Ts (1 + pd1)(1 + pd2) / 8
    Kp = kc - 2 Kd / Ts = kc [1 - (1 + pd1)(1 + pd2)/4]

The zeros pd1, pd2 cancel two plant poles (by default the two closest to the
origin, which are the two the paper cancels: -0.9583 and 0.9279), and kc sets the
loop gain: for a target phase margin, a target crossover frequency, or directly.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.optimize import brentq

from eapopt._util.casadi_backend import SolverInfo
from eapopt.errors import DesignError
from eapopt.loop.pid import PID
from eapopt.loop.stability_margins import Margins, margins
from eapopt.models.polynomial import PolynomialModel, as_model

__all__ = ["PaperDesign", "design_paper", "pid_from_pole_cancellation", "cancellation_form", "PI_ZERO"]

_POLE_MATCH_TOL = 5e-3  # how close a requested pole must be to a plant pole


@dataclass(frozen=True)
class PaperDesign:
    """Result of :func:`design_paper`.

    Attributes
    ----------
    pid : PID
        The design (method ``"paper"``).
    kc, pd1, pd2 : float or complex
        eq. (5)'s gain and zeros (pd1, pd2 are the cancelled plant poles, possibly rounded).
    target : dict
        What set kc: ``{"pm_deg": ...}``, ``{"crossover_hz": ...}`` or ``{"kc": ...}``.
    design_crossover_hz : float
        The crossover at which kc was set (nan when kc was given).
    margins : Margins
        The loop margins of the design (every crossover; the linear loop).
    plant_poles, uncancelled_poles : tuple of complex
    solver : SolverInfo
        How kc was found (closed form, Brent's method on the phase condition), and the time.
    warnings : tuple of str
        A cancelled pole outside the band the model's data support (``supported_band_hz``).
    note : str
        Why other poles than the two nearest the origin were cancelled (``""`` when they were).
    """

    pid: PID
    kc: float
    pd1: complex
    pd2: complex
    target: dict
    design_crossover_hz: float
    margins: Margins
    plant_poles: tuple
    uncancelled_poles: tuple
    solver: SolverInfo | None = None
    warnings: tuple[str, ...] = ()
    note: str = ""

    @property
    def Ts(self) -> float:
        return self.pid.Ts

    def tf_num_den(self):
        """C(z) of the design (so a PaperDesign works wherever a PID's loop is needed)."""
        return self.pid.tf_num_den()

    @property
    def design(self) -> PID:
        """Alias of :attr:`pid` (every result with a design exposes ``.design``)."""
        return self.pid

    def to_dict(self) -> dict[str, Any]:
        def c(z):
            z = complex(z)
            return z.real if abs(z.imag) < 1e-15 else [z.real, z.imag]

        return {
            "pid": self.pid.to_dict(),
            "kc": self.kc,
            "pd1": c(self.pd1),
            "pd2": c(self.pd2),
            "target": dict(self.target),
            "design_crossover_hz": self.design_crossover_hz,
            "margins": self.margins.to_dict(),
            "plant_poles": [c(p) for p in self.plant_poles],
            "uncancelled_poles": [c(p) for p in self.uncancelled_poles],
            "solver": None if self.solver is None else self.solver.to_dict(),
            "warnings": list(self.warnings),
            "note": self.note,
        }


def pid_from_pole_cancellation(kc: float, pd1: complex, pd2: complex, Ts: float) -> tuple[float, float, float]:
    """(Kp, Ki, Kd) of eq. (4) equal to eq. (5) with gain kc and zeros pd1, pd2."""
    s = complex(pd1) + complex(pd2)
    p = complex(pd1) * complex(pd2)
    if abs(s.imag) > 1e-12 or abs(p.imag) > 1e-12:
        raise DesignError("the cancelled zeros must be real or a complex-conjugate pair")
    s, p = s.real, p.real
    one_plus = 1.0 + s + p  # (1 + pd1)(1 + pd2)
    one_minus = 1.0 - s + p  # (1 - pd1)(1 - pd2)
    Kd = kc * Ts * one_plus / 8.0
    Ki = kc * one_minus / (2.0 * Ts)
    Kp = kc - 2.0 * Kd / Ts
    return Kp + 0.0, Ki + 0.0, Kd + 0.0  # + 0.0: a zero gain of a negative kc is 0, not -0


def cancellation_form(pid: PID) -> tuple[float, complex, complex]:
    """Inverse map: (kc, pd1, pd2) of eq. (5) for an eq. (4) PID (Tf = 0)."""
    if pid.Tf != 0:
        raise DesignError("eq. (5) describes the eq. (4) law only (Tf = 0)")
    num, _ = pid.tf_num_den()
    kc = num[0]
    if kc == 0:
        raise DesignError("kc = Kp + 2Kd/Ts is zero: eq. (5) is not defined")
    z = np.roots(num / kc)
    return float(kc), complex(z[0]), complex(z[1])


#: The second zero of a design that cancels one real pole: at z = -1 it cancels eq. (4)'s
#: derivative pole, and eq. (5) is the PI ``kc (z - p) / (z - 1)`` (Kd = 0).
PI_ZERO = complex(-1.0, 0.0)


def _units(poles: np.ndarray) -> list[tuple[complex, ...]]:
    """The plant poles as cancellable units, nearest the origin first: a real pole alone, a
    complex pole with its conjugate."""
    out, seen = [], set()
    order = np.argsort(np.abs(poles), kind="stable")
    for i in order:
        if i in seen:
            continue
        p = complex(poles[i])
        seen.add(i)
        if abs(p.imag) <= 1e-12:
            out.append((complex(p.real, 0.0),))
            continue
        j = min((k for k in order if k not in seen), key=lambda k: abs(complex(poles[k]) - p.conjugate()),
                default=None)
        if j is not None:
            seen.add(j)
        out.append((p, p.conjugate()) if p.imag > 0 else (p.conjugate(), p))
    return out


def _candidates(poles: np.ndarray) -> list[tuple[complex, complex]]:
    """Every admissible choice of cancelled zeros, in the order they are tried: the two poles
    nearest the origin (the paper's choice) first, then two real poles or a conjugate pair by
    increasing modulus, then one real pole with the PI zero (:data:`PI_ZERO`)."""
    units = _units(poles)
    reals = [u[0] for u in units if len(u) == 1]
    pairs = [u for u in units if len(u) == 2]
    two = [(a, b) for i, a in enumerate(reals) for b in reals[i + 1:]] + [tuple(u) for u in pairs]
    two = [tuple(sorted(c, key=lambda z: (z.real, z.imag))) for c in two]
    two.sort(key=lambda c: abs(c[0]) + abs(c[1]))
    ones = [(r, PI_ZERO) for r in reals]
    return two + ones


def _choose_cancelled(poles: np.ndarray, cancel: Sequence[complex] | None) -> tuple[complex, complex]:
    if cancel is None:
        if poles.size == 0:
            raise DesignError("pole cancellation needs a plant pole to cancel, and this plant (an FIR model) "
                              "has none: use eapopt tune or --method convex")
        return _candidates(poles)[0]
    cancel = list(cancel)
    if len(cancel) == 1:  # a complex pole brings its conjugate; a real one is cancelled by a PI
        c = complex(cancel[0])
        cancel = [c, c.conjugate()] if abs(c.imag) > 1e-12 else [c, None]
    if len(cancel) != 2:
        raise DesignError(f"cancel needs one or two poles, got {len(cancel)}")
    a, b = (None if c is None else complex(c) for c in cancel)
    if b is not None and (abs((a + b).imag) > 1e-9 * max(1.0, abs(a)) or abs((a * b).imag) > 1e-9):
        raise DesignError(f"the cancelled poles {_z(a)} and {_z(b)} are neither both real nor a complex-conjugate "
                          "pair (eq. (5)'s zeros must be, for real gains)")
    cancel = [a] if b is None else [a, b]
    chosen = []
    remaining = list(poles)
    for c in cancel:
        c = complex(c)
        if not remaining:
            raise DesignError(f"cannot cancel {c:g}: no plant pole left")
        d = [abs(c - p) for p in remaining]
        i = int(np.argmin(d))
        if d[i] > _POLE_MATCH_TOL:
            plist = ", ".join(f"{p.real:.6g}" if abs(p.imag) < 1e-12 else f"{p:.6g}" for p in poles)
            raise DesignError(f"cannot cancel {_z(c)}: the plant has no pole there (poles: {plist})")
        chosen.append(c)
        remaining.pop(i)
    return (chosen[0], chosen[1]) if len(chosen) == 2 else (chosen[0], PI_ZERO)


def _z(p: complex) -> str:
    p = complex(p)
    return f"{p.real:.6g}" if abs(p.imag) < 1e-12 else f"{p.real:.6g}{p.imag:+.6g}j"


def _loop_shape_response(model: PolynomialModel, pd1: complex, pd2: complex, f_hz: np.ndarray) -> np.ndarray:
    """L1(e^{jw}) = (z - pd1)(z - pd2)/(z^2 - 1) * P(z): the loop for kc = 1."""
    z = np.exp(2j * np.pi * np.asarray(f_hz) * model.Ts)
    return (z - pd1) * (z - pd2) / (z * z - 1.0) * model.frequency_response(f_hz)


def _kc_for_crossover(model, pd1, pd2, f_hz: float) -> float:
    return 1.0 / float(np.abs(_loop_shape_response(model, pd1, pd2, np.array([f_hz]))[0]))


def _crossover_for_pm(model, pd1, pd2, pm_deg: float) -> float:
    """Lowest frequency at which the kc = 1 loop has the phase 180 - pm (for kc > 0)."""
    fN = 0.5 / model.Ts
    f = np.logspace(math.log10(fN) - 7, math.log10(fN * (1 - 1e-6)), 20000)

    def pm_at(fv):
        ang = np.degrees(np.angle(_loop_shape_response(model, pd1, pd2, np.atleast_1d(fv))))
        return 180.0 - np.abs(ang)

    g = pm_at(f) - pm_deg
    idx = np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)
    # only sign changes from above the target to below (PM falling through the target)
    idx = [i for i in idx if g[i] > 0]
    if not idx:
        pm = pm_at(f)
        raise DesignError(
            f"no kc gives a {pm_deg:g} deg phase margin with these cancelled poles: over crossover "
            f"frequencies below Nyquist the margin only spans {pm.min():.2f} to {pm.max():.2f} deg"
        )
    i = idx[0]
    return brentq(lambda fv: float(pm_at(fv)[0]) - pm_deg, f[i], f[i + 1], xtol=1e-14, rtol=1e-14)


def _kc_for_target(model, p1, p2, pm_deg, crossover_hz, kc) -> tuple[float, float, dict]:
    """(design crossover (Hz, nan for a given kc), kc, target) for exactly one given target."""
    fN = 0.5 / model.Ts
    if pm_deg is not None:
        if not 0 < pm_deg < 180:
            raise DesignError(f"phase-margin target must lie in (0, 180) deg, got {pm_deg:g}")
        f_c = _crossover_for_pm(model, p1, p2, float(pm_deg))
        return f_c, _kc_for_crossover(model, p1, p2, f_c), {"pm_deg": float(pm_deg)}
    if crossover_hz is not None:
        if not 0 < crossover_hz < fN:
            raise DesignError(f"crossover target {crossover_hz:g} Hz must lie in (0, Nyquist = {fN:g} Hz)")
        f_c = float(crossover_hz)
        return f_c, _kc_for_crossover(model, p1, p2, f_c), {"crossover_hz": f_c}
    if not (math.isfinite(kc) and kc > 0):
        raise DesignError(f"kc must be a positive number, got {kc!r}")
    return math.nan, float(kc), {"kc": float(kc)}


def _checked_margins(model, pid: PID, f_c: float, kc_val: float, target: dict) -> Margins:
    """The loop margins of the design; DesignError if the loop is unstable or misses its target."""
    m = margins(model, pid)
    if not m.closed_loop_stable:
        worst = max(m.closed_loop_poles, key=abs)
        raise DesignError(
            f"the paper design on this model is closed-loop unstable (pole {complex(worst):.6g}, |p| = "
            f"{abs(worst):.6g}): pole cancellation with kc = {kc_val:.6g} does not stabilise this plant"
        )
    first = m.gain_crossovers[0] if m.gain_crossovers else None
    if math.isfinite(f_c) and (first is None or abs(first.frequency_hz - f_c) > 1e-6 * f_c):
        at = "no gain crossover" if first is None else f"its first gain crossover at {first.frequency_hz:.4g} Hz"
        raise DesignError(
            f"the target {target} is met only at a crossover of {f_c:.4g} Hz, but with kc = {kc_val:.6g} the loop has "
            f"{at} (PM {m.phase_margin_deg:.2f} deg there): no kc reaches this target at the main crossover"
        )
    return m


def design_paper(
    model: PolynomialModel,
    *,
    pm_deg: float | None = None,
    crossover_hz: float | None = None,
    kc: float | None = None,
    cancel: Sequence[complex] | None = None,
    pole_digits: int | None = None,
    Ka: float = 0.0,
    u_min: float = -math.inf,
    u_max: float = math.inf,
    antiwindup: str = "back-calculation",
    name: str = "paper design",
    Ts: float | None = None,
    method: str = "zoh",
    supported_band_hz: tuple[float, float] | None = None,
) -> PaperDesign:
    """The paper's pole-cancellation PID design.

    Parameters
    ----------
    model : PolynomialModel or control.TransferFunction / StateSpace
        A stable plant with at least one pole.  A SISO python-control system is
        converted (:func:`eapopt.models.polynomial.from_control`); a continuous one needs ``Ts`` and
        is discretised by ``method`` (ZOH by default; a one-line ``UserWarning`` says so).
    pm_deg, crossover_hz, kc : float, optional
        Exactly one sets kc: a phase-margin target (at the lowest crossover that
        reaches it), a crossover frequency (Hz), or kc itself.  Default: 60 deg.
    cancel : sequence of one or two complex, optional
        The plant poles to cancel (each within 5e-3 of a plant pole): two real poles, a
        complex-conjugate pair (one complex pole brings its conjugate), or one real pole
        (the second zero at z = -1: a PI).  Default: the two nearest the origin (the paper's
        choice on eq. (3)) when they are both real or a conjugate pair; else (a real pole and
        half a pair, or a plant of one pole) the first admissible choice that meets the target
        (two real poles or a pair by increasing modulus, then one real pole), said in
        :attr:`PaperDesign.note`.
    pole_digits : int, optional
        Round the cancelled poles to this many decimals, as the paper's Table 2
        prints them (4), instead of cancelling them exactly.
    Ka, u_min, u_max, antiwindup
        Carried into the returned :class:`PID`; they do not change the linear design.
        Without limits the design is unsaturated (``u_min = -inf``, ``u_max = inf``) and
        ``Ka = 0`` (anti-windup acts only in saturation).  With finite limits, give the
        back-calculation gain you want: ``Ka = 0`` then means saturation without
        anti-windup.  The paper's choice (Ka = 50, +-7 V) is
        :func:`eapopt.study.paper_design`.
    name : str
        The design's label (``PID.name``).
    Ts, method : float, str, optional
        For a continuous python-control plant: the sampling period (s) and the discretisation
        method (``control.sample_system``).
    supported_band_hz : (f_lo, f_hi), optional
        The band where the model's identification data had power (``FitResult.excitation``'s
        ``supported_hz``; ``eapopt design`` reads it from the model JSON).  A cancelled pole whose
        natural frequency ``min(|ln p| / (2 pi Ts), Nyquist)`` lies above ``f_hi`` is one the
        experiment never excited: the design is made but carries a warning.

    Raises
    ------
    DesignError
        Unstable plant, no pole, a requested pole the plant lacks, a
        crossover at or above Nyquist, a PM or crossover target that no kc reaches at
        the loop's first (lowest) gain crossover, a closed loop that the design leaves
        unstable, conflicting targets.
    """
    # Long because of its signature and numpydoc; the body is short.
    t0 = time.perf_counter()
    model = as_model(model, Ts, method)
    given = [x is not None for x in (pm_deg, crossover_hz, kc)]
    if sum(given) > 1:
        raise DesignError("give only one of pm_deg, crossover_hz and kc")
    if not any(given):
        pm_deg = 60.0
    if not model.is_stable():
        bad = [p for p in model.poles() if abs(p) >= 1 - 1e-9]
        raise DesignError(
            "the paper's design needs a stable plant; pole(s) on or outside the unit circle: "
            + ", ".join(f"{p.real:.6g}" if abs(p.imag) < 1e-12 else f"{p:.6g}" for p in bad)
        )
    sign = -1.0 if float(model.dc_gain()) < 0 else 1.0  # a negative plant is shaped as -P, its gains negated
    shaped = model if sign > 0 else model.replace(B=tuple(-float(b) for b in model.B))
    poles = model.poles()
    first = _choose_cancelled(poles, cancel)
    nearest = cancel is None and _is_nearest(poles, first)
    tries = [first] if cancel is not None or nearest else [first] + [c for c in _candidates(poles) if c != first]
    errors = []
    for cand in tries:
        p1, p2 = cand
        if pole_digits is not None:
            p1 = complex(round(p1.real, pole_digits), round(p1.imag, pole_digits))
            p2 = complex(round(p2.real, pole_digits), round(p2.imag, pole_digits))
        try:
            f_c, kc_val, target = _kc_for_target(shaped, p1, p2, pm_deg, crossover_hz, kc)
            kc_val *= sign
            Kp, Ki, Kd = pid_from_pole_cancellation(kc_val, p1, p2, model.Ts)
            pid = PID(Kp=Kp, Ki=Ki, Kd=Kd, Ka=Ka, Ts=model.Ts, u_min=u_min, u_max=u_max,
                      antiwindup=antiwindup, method="paper", name=name)
            m = _checked_margins(model, pid, f_c, kc_val, target)
            break
        except DesignError as exc:
            errors.append(str(exc))
    else:
        if len(tries) == 1:
            raise DesignError(errors[0])
        raise DesignError(f"no choice of cancelled poles works on this plant ({len(tries)} tried); with the two "
                          f"nearest the origin ({_pair_text(first)}): {errors[0]}")
    note = "" if cancel is not None else _choice_note(poles, first, cand, errors)
    if sign < 0:
        note = ((note + "; ") if note else "") + (f"the plant's DC gain is negative ({float(model.dc_gain()):.4g}): "
                                                   "kc is set on -P and negated, so every gain is negative")
    remaining = list(poles)
    for c in (p1, p2):
        if c == PI_ZERO and not any(abs(c - p) <= _POLE_MATCH_TOL for p in remaining):
            continue
        i = int(np.argmin([abs(c - p) for p in remaining]))
        remaining.pop(i)
    how = ("kc = 1/|L1| at the crossover where 180 - |angle L1| = PM (Brent)" if pm_deg is not None else
           "kc = 1/|L1| at the given crossover" if crossover_hz is not None else "kc given")
    info = SolverInfo(True, "closed form", f"eqs. (4)-(5) matched; {how}", 0, time.perf_counter() - t0)
    return PaperDesign(
        pid=pid, kc=kc_val, pd1=p1, pd2=p2, target=target, design_crossover_hz=f_c,
        margins=m, plant_poles=tuple(complex(p) for p in poles),
        uncancelled_poles=tuple(complex(p) for p in remaining), solver=info,
        warnings=_unsupported_cancellations([c for c in (p1, p2) if c != PI_ZERO], model.Ts, supported_band_hz),
        note=note,
    )


def _nearest(poles: np.ndarray) -> list[complex]:
    return [complex(poles[i]) for i in np.argsort(np.abs(poles), kind="stable")[:2]]


def _is_nearest(poles: np.ndarray, pair) -> bool:
    """Whether ``pair`` is the two poles nearest the origin (the paper's choice)."""
    near = _nearest(poles)
    return len(near) == 2 and {complex(pair[0]), complex(pair[1])} == set(near)


def _choice_note(poles: np.ndarray, first, used, errors: list[str]) -> str:
    """Why the default cancelled other poles than the two nearest the origin ("" when it did not)."""
    near = _nearest(poles)
    if _is_nearest(poles, used):
        return ""
    if len(near) < 2:
        why = "the plant has one pole"
    elif used != first:
        why = f"with {_pair_text(first)}: {errors[0]}"
    else:
        why = f"the two nearest the origin, {_z(near[0])} and {_z(near[1])}, are neither both real nor a pair"
    return f"cancelled {_pair_text(used)} ({why})"


def _pair_text(pair) -> str:
    a, b = pair
    if b == PI_ZERO:
        return f"{_z(a)} alone, a PI"
    if abs(complex(a).imag) > 1e-12:
        return f"the pair {_z(a)}, {_z(b)}"
    return f"{_z(a)} and {_z(b)}"


def _unsupported_cancellations(cancelled, Ts: float, band) -> tuple[str, ...]:
    """Warnings for cancelled poles above the band the identification data support."""
    if band is None:
        return ()
    lo, hi = (float(v) for v in band)
    out = []
    for p in cancelled:
        p = complex(p)
        # natural frequency, at most Nyquist (a negative real pole oscillates at Nyquist)
        f = min(abs(np.log(p)) / (2 * math.pi * Ts), 0.5 / Ts) if p != 0 else 0.5 / Ts
        if f > hi * (1 + 1e-9):
            z = f"{p.real:.4g}" if abs(p.imag) < 1e-12 else f"{p.real:.4g}{p.imag:+.4g}j"
            out.append(f"the design cancels the pole {z} ({f:.4g} Hz), outside the band the model's data support "
                       f"({lo:.4g}-{hi:.4g} Hz): the experiment never excited it, so the cancellation rests on "
                       f"an extrapolation (identify with an input that reaches it: eapopt experiment)")
    return tuple(out)
