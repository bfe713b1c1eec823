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

__all__ = ["PaperDesign", "design_paper", "pid_from_pole_cancellation", "cancellation_form"]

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
    return Kp, Ki, Kd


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


def _choose_cancelled(poles: np.ndarray, cancel: Sequence[complex] | None) -> tuple[complex, complex]:
    if cancel is None:
        order = np.argsort(np.abs(poles))
        if poles.size < 2:
            raise DesignError(f"the plant has {poles.size} pole(s); pole cancellation needs two")
        chosen = sorted([complex(poles[order[0]]), complex(poles[order[1]])], key=lambda z: (z.real, z.imag))
        # a complex pole must come with its conjugate
        if abs(chosen[0].imag) > 1e-12 and abs(chosen[0] - chosen[1].conjugate()) > 1e-9:
            raise DesignError("the two poles closest to the origin are not a conjugate pair; name them with cancel=")
        return chosen[0], chosen[1]
    cancel = list(cancel)
    if len(cancel) != 2:
        raise DesignError(f"cancel needs exactly two poles, got {len(cancel)}")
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
            raise DesignError(f"cannot cancel {c.real:g}: the plant has no pole there (poles: {plist})")
        chosen.append(c)
        remaining.pop(i)
    return chosen[0], chosen[1]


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
        A stable plant with at least two poles.  A SISO python-control system is
        converted (:func:`eapopt.models.polynomial.from_control`); a continuous one needs ``Ts`` and
        is discretised by ``method`` (ZOH by default; a one-line ``UserWarning`` says so).
    pm_deg, crossover_hz, kc : float, optional
        Exactly one sets kc: a phase-margin target (at the lowest crossover that
        reaches it), a crossover frequency (Hz), or kc itself.  Default: 60 deg.
    cancel : pair of complex, optional
        The plant poles to cancel (each within 5e-3 of a plant pole).  Default: the
        two closest to the origin (the paper's choice on eq. (3)).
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
        Unstable plant, fewer than two poles, a requested pole the plant lacks, a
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
    poles = model.poles()
    p1, p2 = _choose_cancelled(poles, cancel)
    if pole_digits is not None:
        p1 = complex(round(p1.real, pole_digits), round(p1.imag, pole_digits))
        p2 = complex(round(p2.real, pole_digits), round(p2.imag, pole_digits))
    f_c, kc_val, target = _kc_for_target(model, p1, p2, pm_deg, crossover_hz, kc)
    Kp, Ki, Kd = pid_from_pole_cancellation(kc_val, p1, p2, model.Ts)
    pid = PID(Kp=Kp, Ki=Ki, Kd=Kd, Ka=Ka, Ts=model.Ts, u_min=u_min, u_max=u_max,
              antiwindup=antiwindup, method="paper", name=name)
    m = _checked_margins(model, pid, f_c, kc_val, target)
    remaining = list(poles)
    for c in (p1, p2):
        i = int(np.argmin([abs(c - p) for p in remaining]))
        remaining.pop(i)
    how = ("kc = 1/|L1| at the crossover where 180 - |angle L1| = PM (Brent)" if pm_deg is not None else
           "kc = 1/|L1| at the given crossover" if crossover_hz is not None else "kc given")
    info = SolverInfo(True, "closed form", f"eqs. (4)-(5) matched; {how}", 0, time.perf_counter() - t0)
    return PaperDesign(
        pid=pid, kc=kc_val, pd1=p1, pd2=p2, target=target, design_crossover_hz=f_c,
        margins=m, plant_poles=tuple(complex(p) for p in poles),
        uncancelled_poles=tuple(complex(p) for p in remaining), solver=info,
        warnings=_unsupported_cancellations((p1, p2), model.Ts, supported_band_hz),
    )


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
