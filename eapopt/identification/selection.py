"""Choosing among the local minima of a fit: which ones the data cannot rule out, and which to return.

The prediction-error criterion of a model whose input excites only part of the band has
several minima that fit the data equally well and differ where the data carry no
information.  The choice is made in three steps (docs/identification.md, "The right one
among equals"):

1. **Distinct minima.**  Candidates from different starts are the same minimum when their
   losses agree to 1e-7 (relative) and their frequency responses to 1e-3 (relative, on a
   grid up to Nyquist).
2. **The minima the data cannot rule out.**  A likelihood-ratio test against the lowest
   loss: minimum ``i`` is kept when ``LR_i = N ln(V_i / V_min) <= chi2_{1-alpha}(d)``, the
   (1 - alpha) quantile of the chi-square distribution with ``d`` = number of estimated
   parameters (Wilks: under the hypothesis that ``theta_i`` is the true parameter, ``LR_i``
   is asymptotically chi2(d); the set is the likelihood-ratio confidence region of theta
   at level 1 - alpha, default 95 %).
3. **The physical principle** among those kept, each preference applied only when at least
   one candidate meets it, in this order: a *stable* plant; *no exactly cancelled pole/zero
   pair* (removing the closest pair changes the loss by less than the chi2(k) 95 % quantile,
   k the coefficients removed: the minimum is a lower-order model in disguise); *minimum
   phase* (a zero outside the unit circle that the data do not demand); *no resonance above
   the excited band* (a complex pole pair with damping ratio below 1/sqrt(2), i.e. a peak of
   |G| the data cannot show; a real pole, a negative one included, gives no peak below
   Nyquist); *no mode above the excited band that outlasts the slowest mode inside it* (a mode
   the input does not excite must not ring longer than anything the data show).  Among what
   remains, the lowest loss.
   ``rank="validation"`` replaces the principle by the best mean validation fit among the
   minima kept in step 2 (opt-in; reported as such).

The kept minima other than the chosen one are returned as alternatives, with their
frequency response relative to the chosen one where it matters: inside the excited band
(where they must agree) and above it (where the data cannot tell them apart).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from eapopt._util.quantiles import chi2_quantile
from eapopt.models.polynomial import PolynomialModel

__all__ = ["MinimumCheck", "check_minimum", "indistinguishable_threshold", "distinct_minima", "Alternative",
           "alternative", "comparison_frequencies", "SAME_LOSS_RTOL", "SAME_RESPONSE_RTOL"]

#: Two candidates are the same minimum when their losses agree to this (relative) ...
SAME_LOSS_RTOL = 1e-7
#: ... and their frequency responses to this (relative to the largest |G| on the grid).
SAME_RESPONSE_RTOL = 1e-3
_CANCEL_LEVEL = 0.95


def indistinguishable_threshold(n_parameters: int, alpha: float = 0.05) -> float:
    """The chi-square quantile ``chi2_{1-alpha}(d)`` bounding ``N ln(V_i / V_min)``."""
    return chi2_quantile(1.0 - alpha, max(int(n_parameters), 1))


@dataclass(frozen=True)
class MinimumCheck:
    """What the principle looks at in one minimum.

    Attributes
    ----------
    stable : bool
        Every pole of the plant G strictly inside the unit circle.
    minimum_phase : bool
        Every zero of G inside the unit circle.
    cancellation : dict or None
        An exactly cancelled pair: ``{"pole", "zero", "lr", "limit"}`` (removing it raises
        ``N ln V`` by ``lr`` < ``limit``), else None.
    outlasting : tuple of dict
        Poles above the excited band whose time constant exceeds the slowest in-band pole's:
        ``{"pole", "f_hz", "tau_s", "tau_in_band_s"}``.
    resonances : tuple of dict
        Complex pole pairs above the excited band with damping ratio below 1/sqrt(2):
        ``{"pole", "f_hz", "damping"}``.
    """

    stable: bool
    minimum_phase: bool
    cancellation: dict | None
    outlasting: tuple[dict, ...] = field(default=())
    resonances: tuple[dict, ...] = field(default=())

    def flags(self) -> tuple[str, ...]:
        out = []
        if not self.stable:
            out.append("unstable plant")
        if self.cancellation is not None:
            c = self.cancellation
            out.append(f"exactly cancelled pair (pole {_c(c['pole'])}, zero {_c(c['zero'])}: "
                       f"removing it changes N ln V by {c['lr']:.3g} < {c['limit']:.3g})")
        if not self.minimum_phase:
            out.append("non-minimum-phase zero")
        for m in self.resonances:
            out.append(f"resonance at {m['f_hz']:.4g} Hz above the excited band (zeta {m['damping']:.2g})")
        for m in self.outlasting:
            out.append(f"mode at {m['f_hz']:.4g} Hz above the excited band outlasts the in-band modes "
                       f"(tau {m['tau_s']:.3g} s > {m['tau_in_band_s']:.3g} s)")
        return tuple(out)


def _c(z) -> str:
    z = complex(*z) if isinstance(z, (list, tuple)) else complex(z)
    return f"{z.real:.4g}" if abs(z.imag) < 1e-12 else f"{z.real:.4g}{z.imag:+.4g}j"


def _mode(p: complex, Ts: float) -> tuple[float, float]:
    """(natural frequency in Hz, at most Nyquist; time constant in s, inf for |p| >= 1) of a discrete pole."""
    p = complex(p)
    if p == 0:
        return 0.5 / Ts, 0.0
    s = np.log(p) / Ts
    tau = -1.0 / s.real if s.real < 0 else math.inf
    return float(min(abs(s) / (2 * math.pi), 0.5 / Ts)), float(tau)


def _outlasting(model: PolynomialModel, f_hi: float) -> tuple[dict, ...]:
    """Poles above the band ``f_hi`` decaying slower than every pole inside it (none when the
    band reaches Nyquist, :func:`.excitation.supported_band`)."""
    modes = [(p, *_mode(p, model.Ts)) for p in model.poles()]
    inband = [tau for _, f, tau in modes if f <= f_hi]
    if not inband or f_hi <= 0 or f_hi >= 0.5 / model.Ts * (1 - 1e-9):
        return ()
    ref = max(inband)
    return tuple({"pole": [float(p.real), float(p.imag)], "f_hz": f, "tau_s": tau, "tau_in_band_s": ref}
                 for p, f, tau in modes if f > f_hi and tau > ref and p.imag >= 0)


def _resonances(model: PolynomialModel, f_hi: float) -> tuple[dict, ...]:
    """Complex pole pairs above ``f_hi`` with damping ratio below 1/sqrt(2) (a peak of |G|)."""
    if f_hi <= 0 or f_hi >= 0.5 / model.Ts * (1 - 1e-9):
        return ()
    out = []
    for p in model.poles():
        if p.imag > 1e-12 * max(1.0, abs(p)):
            f, _ = _mode(p, model.Ts)
            s = np.log(complex(p))
            zeta = float(-s.real / abs(s))
            if f > f_hi and zeta < 1 / math.sqrt(2):
                out.append({"pole": [float(p.real), float(p.imag)], "f_hz": f, "damping": zeta})
    return tuple(out)


def _deflate(p_asc, root: complex) -> np.ndarray:
    """The polynomial (ascending q^-1, i.e. descending z) without the factor of ``root`` (and its conjugate)."""
    r = complex(root)
    fac = np.real(np.poly([r, r.conjugate()])) if abs(r.imag) > 1e-12 else np.array([1.0, -r.real])
    q, _ = np.polydiv(np.trim_zeros(np.asarray(p_asc, float), "b"), fac)
    return q


def _sse(model: PolynomialModel, exps) -> float:
    with np.errstate(all="ignore"):
        tot = 0.0
        for d in exps:
            e = model.residuals(d.y, d.u)
            tot += float(e @ e)
    return tot if math.isfinite(tot) else math.inf


def _cancellation(model: PolynomialModel, exps, sse: float) -> dict | None:
    """The closest pole/zero pair of G, if removing it does not change the loss significantly."""
    poles, zeros = model.poles(), model.zeros()
    if poles.size == 0 or zeros.size == 0 or not (sse > 0 and math.isfinite(sse)):
        return None
    i, j = np.unravel_index(np.argmin(np.abs(poles[:, None] - zeros[None, :])), (poles.size, zeros.size))
    p, z = complex(poles[i]), complex(zeros[j])
    if (abs(p.imag) > 1e-12) != (abs(z.imag) > 1e-12):
        return None
    try:
        kw = {"B": _deflate(model.B, z)}
        if model.structure in ("oe", "bj"):
            kw["F"] = _deflate(model.F, p)
        else:
            kw["A"] = _deflate(model.A, p)
            if model.structure == "armax" and len(model.C) > 1:  # the noise model C/A keeps its shape
                rc = np.roots(model.C)
                kw["C"] = _deflate(model.C, complex(rc[np.argmin(np.abs(rc - p))]))
        reduced = model.replace(**kw)
    except Exception:  # noqa: BLE001 - a degenerate polynomial: no cancellation test
        return None
    k = (2 if abs(p.imag) > 1e-12 else 1) * len(kw)
    N = sum(d.n for d in exps)
    lr = N * math.log(max(_sse(reduced, exps), 1e-300) / sse)
    limit = chi2_quantile(_CANCEL_LEVEL, k)
    if lr < limit:
        return {"pole": [p.real, p.imag], "zero": [z.real, z.imag], "lr": float(lr), "limit": limit}
    return None


def check_minimum(model: PolynomialModel, exps, f_hi: float) -> MinimumCheck:
    """The :class:`MinimumCheck` of one minimum (``exps``: the estimation data, offsets removed)."""
    if model.structure == "ar":
        return MinimumCheck(True, True, None, ())
    zeros = model.zeros()
    mp = bool(np.all(np.abs(zeros) < 1.0)) if zeros.size else True
    canc = _cancellation(model, exps, _sse(model, exps))
    return MinimumCheck(model.is_stable(), mp, canc, _outlasting(model, f_hi), _resonances(model, f_hi))


def _response_grid(Ts: float) -> np.ndarray:
    nyq = 0.5 / Ts
    return np.r_[np.logspace(math.log10(nyq) - 4, math.log10(nyq), 60)]


def distinct_minima(models: Sequence[PolynomialModel], losses: Sequence[float]) -> list[int]:
    """For every candidate, the index of the first candidate that is the same minimum."""
    if not models:
        return []
    f = _response_grid(models[0].Ts)
    with np.errstate(all="ignore"):
        G = [m.frequency_response(f) if m.structure != "ar" else np.zeros(f.size, complex) for m in models]
    rep: list[int] = []
    for i, (Gi, Li) in enumerate(zip(G, losses)):
        same = i
        for j in sorted(set(rep)):
            Lj, Gj = losses[j], G[j]
            if not (math.isfinite(Li) and math.isfinite(Lj)):
                continue
            scale = max(float(np.max(np.abs(Gj))), 1e-300)
            if (abs(Li - Lj) <= SAME_LOSS_RTOL * max(abs(Lj), 1e-300)
                    and float(np.max(np.abs(Gi - Gj))) <= SAME_RESPONSE_RTOL * scale):
                same = j
                break
        rep.append(same)
    return rep


def comparison_frequencies(f_hi: float, Ts: float) -> np.ndarray:
    """Where alternatives are compared: the band edge, 3, 10, 30, 100 times it, and Nyquist."""
    nyq = 0.5 / Ts
    f_hi = f_hi if f_hi > 0 else nyq / 100
    f = [f_hi * k for k in (1, 3, 10, 30, 100) if f_hi * k < 0.95 * nyq] + [nyq * (1 - 1e-9)]
    return np.asarray(sorted(set(f)), float)  # not np.unique: numpy 2.4 imports numpy.ma for it


@dataclass(frozen=True)
class Alternative:
    """A minimum the data cannot rule out, other than the selected one.

    Attributes
    ----------
    start : str
        The start that reached it.
    loss : float
        Its loss; ``lr`` is ``N ln(loss / lowest loss)`` and ``limit`` the chi-square bound.
    model : PolynomialModel
    flags : tuple of str
        What the principle holds against it (empty: it lost on loss alone).
    in_band_rel_diff : float
        Largest ``|G_alt - G| / |G|`` inside the excited band (where the data constrain G).
    f_hz, gain_ratio, phase_diff_deg : tuple of float
        ``|G_alt / G|`` and ``angle(G_alt / G)`` at :func:`comparison_frequencies`.
    """

    start: str
    loss: float
    lr: float
    limit: float
    model: PolynomialModel
    flags: tuple[str, ...]
    in_band_rel_diff: float
    f_hz: tuple[float, ...]
    gain_ratio: tuple[float, ...]
    phase_diff_deg: tuple[float, ...]

    def to_dict(self) -> dict:
        return {"start": self.start, "loss": self.loss, "lr": self.lr, "limit": self.limit,
                "model": self.model.to_dict(), "flags": list(self.flags), "in_band_rel_diff": self.in_band_rel_diff,
                "f_hz": list(self.f_hz), "gain_ratio": list(self.gain_ratio),
                "phase_diff_deg": list(self.phase_diff_deg)}

    def describe(self) -> str:
        at = ", ".join(f"x{g:.3g} ({p:+.3g} deg) at {f:.4g} Hz"
                       for f, g, p in zip(self.f_hz, self.gain_ratio, self.phase_diff_deg))
        fl = f" [{'; '.join(self.flags)}]" if self.flags else ""
        return (f"{self.start}: loss {self.loss:.6g} (LR {self.lr:.3g} <= {self.limit:.4g}); |G| differs by "
                f"{100 * self.in_band_rel_diff:.3g} % at most in the band; gain {at}{fl}")


def alternative(start: str, loss: float, lr: float, limit: float, model: PolynomialModel, chosen: PolynomialModel,
                flags: Sequence[str], band: tuple[float, float]) -> Alternative:
    """An :class:`Alternative`: ``model`` compared with the ``chosen`` one."""
    f_lo, f_hi = band
    f = comparison_frequencies(f_hi, chosen.Ts)
    fb = np.linspace(max(f_lo, 1e-9), max(f_hi, f_lo + 1e-9), 50)
    with np.errstate(all="ignore"):
        G0, G1 = chosen.frequency_response(f), model.frequency_response(f)
        r = G1 / G0
        Gb0, Gb1 = chosen.frequency_response(fb), model.frequency_response(fb)
        inband = float(np.max(np.abs(Gb1 - Gb0) / np.abs(Gb0)))
    return Alternative(start, float(loss), float(lr), float(limit), model, tuple(flags), inband,
                       tuple(float(v) for v in f), tuple(float(v) for v in np.abs(r)),
                       tuple(float(v) for v in np.degrees(np.angle(r))))


# ------------------------------------------------------------ the ranking stage
@dataclass(frozen=True, eq=False)
class Scored:
    """One candidate minimum with what ranks it (internal to :func:`rank_minima` and ``fit``)."""

    name: str
    res: object  # the solver result (GNResult)
    model: PolynomialModel
    loss: float
    fe: float  # simulation fit on the estimation data (pooled)
    vf: float  # mean simulation fit on the validation experiments
    sf: float  # ... on the step-like ones
    check: MinimumCheck
    solver_flags: tuple[str, ...]
    group: int  # index of the first candidate that is the same minimum
    lr: float  # N ln(loss / lowest loss)
    kept: bool  # not ruled out by the likelihood-ratio test

    @property
    def flags(self) -> tuple[str, ...]:
        out = self.solver_flags + self.check.flags()
        if math.isfinite(self.loss) and not self.kept:
            out += (f"ruled out by the data (LR {self.lr:.4g})",)
        return out


@dataclass(frozen=True)
class Ranking:
    """Outcome of :func:`rank_minima`."""

    scored: tuple[Scored, ...]
    chosen: Scored
    selection: str
    agreement: str
    disagree: bool
    alternatives: tuple[Alternative, ...]
    warnings: tuple[str, ...]


_PREFERENCES = (
    ("stable", lambda c: c.check.stable),
    ("without an exactly cancelled pair", lambda c: c.check.cancellation is None),
    ("minimum phase", lambda c: c.check.minimum_phase),
    ("without a resonance above the excited band", lambda c: not c.check.resonances),
    ("without modes outlasting the excited ones", lambda c: not c.check.outlasting),
)


def _simulation_fits(model: PolynomialModel, exps, vexps) -> tuple[float, float, float]:
    from eapopt.identification.validation import is_step_like, nrmse_fit, pooled_fit

    if model.structure == "ar":
        return math.nan, math.nan, math.nan
    with np.errstate(all="ignore"):
        fe = pooled_fit([d.y for d in exps], [model.simulate(d.u) for d in exps])
        vfs = [nrmse_fit(d.y, model.simulate(d.u)) for d in vexps]
    vf = float(np.mean(vfs)) if vfs else math.nan
    st = [f for f, d in zip(vfs, vexps) if is_step_like(d.u)]
    return (fe if math.isfinite(fe) else -math.inf), vf, (float(np.mean(st)) if st else math.nan)


def rank_minima(cands, models, *, exps, vexps, band: tuple[float, float], n_parameters: int,
                rank: str = "principle", alpha: float = 0.05, linear: bool = False) -> Ranking:
    """Group, test and choose among the candidates ``[(start name, solver result)]`` (the module's steps).

    ``models[i]`` is the model of candidate ``i``; ``exps``/``vexps`` the estimation and validation
    experiments (offsets removed); ``band`` the excited band (Hz); ``linear`` marks a single
    least-squares solution.
    """
    N = sum(d.n for d in exps)
    losses = [float(r.sse) / N if math.isfinite(r.sse) else math.inf for _, r in cands]
    groups = distinct_minima(models, losses)
    finite = [i for i, L in enumerate(losses) if math.isfinite(L)]
    lo = min(losses[i] for i in finite)
    thr = indistinguishable_threshold(n_parameters, alpha)
    scored = []
    seen: dict[int, tuple] = {}  # starts that share one solver result are checked once
    for i, ((nm, r), m) in enumerate(zip(cands, models)):
        lr = N * math.log(losses[i] / lo) if math.isfinite(losses[i]) and lo > 0 else (0.0 if losses[i] == lo else math.inf)
        sflags = (() if r.success else ("not converged",)) + (("noise roots reflected",) if r.reflected else ())
        if id(r) not in seen:
            seen[id(r)] = (*_simulation_fits(m, exps, vexps), check_minimum(m, exps, band[1]))
        fe, vf, sf, check = seen[id(r)]
        scored.append(Scored(nm, r, m, losses[i], fe, vf, sf, check, sflags, groups[i], lr, bool(lr <= thr)))
    kept = [c for c in scored if c.kept]
    reps = [c for c in kept if c.group == scored.index(c)]  # one per distinct minimum
    chosen, selection = _choose(kept, rank, bool(vexps))
    lowest = min((c for c in scored if math.isfinite(c.loss)), key=lambda c: c.loss)
    n_distinct = len({c.group for c in scored if math.isfinite(c.loss)})
    if linear:
        agreement = "one least-squares solution (no local minima)"
    elif n_distinct == 1:
        agreement = f"all {len(finite)} starts reached one minimum (losses agree to {SAME_LOSS_RTOL:g})"
    else:
        agreement = (f"{n_distinct} distinct minima from {len(finite)} starts; {len(reps)} the data cannot rule out "
                     f"(N ln(V/Vmin) <= chi2_{1 - alpha:.2g}({n_parameters}) = {thr:.4g})")
    chosen_rep = scored[chosen.group]
    alts = tuple(alternative(c.name, c.loss, c.lr, thr, c.model, chosen.model, c.flags, band)
                 for c in reps if c is not chosen_rep and c.group != chosen.group)
    warn = []
    if chosen.loss > lowest.loss * (1 + 1e-9):
        why = "; ".join(lowest.flags) or "by its validation fit"
        warn.append(f"selected minimum ({chosen.name}) has a loss {100 * (chosen.loss / lowest.loss - 1):.3g} % above "
                    f"the lowest ({lowest.name}: {why}), chosen by {'validation' if rank == 'validation' else 'the principle'}"
                    f" (docs/identification.md)")
    if alts:
        worst = max(max(abs(math.log(max(g, 1e-300))) for g in a.gain_ratio) for a in alts)
        warn.append(f"the data cannot separate {len(alts) + 1} minima: the {len(alts)} alternative(s) fit as well and "
                    f"differ from the selected model by up to x{math.exp(worst):.3g} in |G| above the excited band "
                    f"(FitResult.alternatives)")
    return Ranking(tuple(scored), chosen, selection, agreement, len(reps) > 1, alts, tuple(warn))


def _choose(kept: Sequence[Scored], rank: str, has_validation: bool) -> tuple[Scored, str]:
    """The chosen candidate and how it was chosen (the principle, or validation when asked)."""
    if rank == "validation" and has_validation and any(math.isfinite(c.vf) for c in kept):
        chosen = max((c for c in kept if math.isfinite(c.vf)), key=lambda c: (c.vf, -c.loss))
        return chosen, "best mean validation fit among the minima the data cannot rule out (rank='validation')"
    pool = list(kept)
    applied = []
    for what, ok in _PREFERENCES:
        keep = [c for c in pool if ok(c)]
        if keep and len(keep) < len(pool):
            applied.append(what)
        pool = keep or pool
    chosen = min(pool, key=lambda c: c.loss)
    if not applied:
        return chosen, "lowest loss"
    return chosen, "lowest loss among the minima the data cannot rule out that are " + ", ".join(applied)
