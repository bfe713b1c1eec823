"""Multi-start screening: score hundreds of candidate gains at once, exactly where it counts.

:func:`screen_points` ranks the starting points of :func:`eapopt.tuning.tune`:

1. every point is simulated with the exact clip (:meth:`ExactSimulator.simulate_batch`,
   one buffered CasADi evaluation per point, plant and scenario; single-step scenarios
   over a shortened horizon first) and scored by the exact objective (for ``settling``,
   :func:`eapopt.loop.metrics.settling_indices` on the whole batch);
2. necessary frequency-domain conditions are checked on the whole batch at once
   (:func:`frequency_prefilter`): closed-loop stability with 0 ... d samples of delay
   (batched companion-matrix eigenvalues: exact), ``Ms``, ``Mt`` and ``max |KS|`` on a
   grid (grid maxima are lower bounds of the true peaks) and the phase margin at the
   grid's gain crossovers (with a tolerance for the interpolation);
3. the exact margins of :mod:`eapopt.loop.stability_margins` are computed only for the points that
   pass, in order of score, until enough feasible starts are known.

A point the prefilter rejects can still be feasible only if a gain crossover falls
between grid points with a phase error above the tolerance; such a point is not lost
for correctness (the result is verified exactly either way), only as a start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping, Sequence

import numpy as np

from eapopt.loop.metrics import settling_indices
from eapopt.loop.noise import noise_gain_of, noise_h2_of, noise_shaping_of
from eapopt.loop.pid import controller_polynomials, law_coefficients
from eapopt.loop.simulation import SimResult
from eapopt.loop.stability_margins import Margins, margins
from eapopt.tuning.constraints import PM_TOL_DEG, REL_TOL, verify_design, well_posedness
from eapopt.tuning.nlp import ExactSimulator
from eapopt.tuning.objectives import scenario_metrics, weighted_value
from eapopt.tuning.tuning_problem import VARIABLES, TuningProblem

__all__ = ["FAST_GRID", "ScreenedPoint", "Screen", "frequency_prefilter", "screen_points",
           "penalised_objective", "sobol_log_points", "sobol_count", "freq_ok", "freq_violation", "has_light_mode"]

#: Frequency grid of the margins while searching; the result is re-verified on the default grid.
FAST_GRID = 2000
#: Phase tolerance of the prefilter at a grid crossover (deg).
PREFILTER_PM_TOL_DEG = 2.0
#: The prefilter's drive-noise estimate (a quadrature on its grid) may exceed the limit by
#: this factor before a point is rejected (the quadrature is not a bound).
PREFILTER_NOISE_FACTOR = 1.5


def freq_ok(tp: TuningProblem, plant, pid, mg) -> bool:
    """Every frequency-domain constraint of ``tp`` on one plant (exact margins ``mg``)."""
    return freq_violation(tp, plant, pid, mg) == 0.0


def freq_violation(tp: TuningProblem, plant, pid, mg, tol_scale: float = 1.0) -> float:
    """Sum of relative violations of the frequency-domain constraints (0 when all hold).

    ``tol_scale`` scales verify_design's tolerances (below 1: stricter than verification, so
    that a search that converges onto a constraint's tolerance edge still verifies)."""
    c = tp.constraints

    def short(value, limit, sense=">=", tol=REL_TOL):  # relative shortfall beyond verify_design's tolerance
        slack = (value - limit) if sense == ">=" else (limit - value)
        return max(0.0, -slack - tol_scale * tol * max(1.0, abs(limit))) / max(1.0, abs(limit))

    v = 0.0
    wp = well_posedness(plant, pid)
    if wp <= 0:
        v += 1.0 - wp
    if not mg.closed_loop_stable:
        v += max(abs(p) for p in mg.closed_loop_poles)
    v += short(mg.phase_margin_deg, c["pm_deg"], tol=PM_TOL_DEG / 180.0)
    if c.get("gm_db") is not None:
        v += sum(short(x.margin, c["gm_db"]) for x in mg.phase_crossovers)
    if c.get("ms_max") is not None:
        v += short(mg.ms, c["ms_max"], "<=")
    if c.get("mt_max") is not None:
        v += short(mg.mt, c["mt_max"], "<=")
    if c.get("delay_margin_samples"):
        v += max(0.0, c["delay_margin_samples"] - mg.max_stable_delay_samples)
    if c.get("noise_gain_max") is not None and v == 0.0:  # dearer: only when the rest holds
        v += short(noise_gain_of(plant, pid, n_grid=1500)[0], c["noise_gain_max"], "<=")
    if c.get("drive_noise_rms") is not None and v == 0.0:
        v += short(tp.noise_std * noise_h2_of(plant, pid, tp.noise_source), c["drive_noise_rms"], "<=")
    return float(v) if math.isfinite(v) else 1e6


#: The number of free variables a screen of ``n_sobol`` points is sized for, and the most
#: it grows by (as a factor of ``n_sobol``) in a larger space.
SOBOL_BASE_DIM, SOBOL_MAX_FACTOR = 4, 8


def sobol_count(n: int, n_free: int) -> int:
    """The Sobol points screened for ``n`` asked (:attr:`SearchOptions.n_sobol`) in a space of
    ``n_free`` free variables: ``n`` up to :data:`SOBOL_BASE_DIM` of them; beyond, the same
    points per axis, ``n ** (n_free / SOBOL_BASE_DIM)``, at most :data:`SOBOL_MAX_FACTOR` ``n``.

    A fixed count thins as the space grows: 256 points over four variables are 4 per axis,
    over five about 3, and a basin narrow in the added variable (a filter ``Tf``) is stepped
    over; 1024 points keep the 4 per axis.

    Parameters
    ----------
    n : int
        The points asked for (0: none).
    n_free : int
        The free variables of the decision space.

    Returns
    -------
    int
        The points to screen.
    """
    n, n_free = int(n), int(n_free)
    if n <= 1 or n_free <= SOBOL_BASE_DIM:
        return n
    return int(min(math.ceil(n ** (n_free / SOBOL_BASE_DIM) - 1e-9), SOBOL_MAX_FACTOR * n))


def sobol_log_points(tp: TuningProblem, n: int, seed: int, floor: Mapping[str, float] | None = None) -> list[dict]:
    """``n`` scrambled-Sobol points, log-uniform over each free gain's bounds.

    ``floor`` gives the lower end of the log range of some variables (the classical
    designs' scale, :func:`eapopt.tuning.starts.gain_floors`); by default a lower bound of 0
    becomes 1e-4 of the upper one.  For the filter Tf the floor is a tenth of the sampling
    period (below it Tustin's filter pole is within 0.2 of z = -1: no filter; Tf = 0 itself
    is the PID structure's).
    """
    if n <= 0:
        return []
    from scipy.stats import qmc

    free = list(tp.free)
    fl = {g: 1e-4 * tp.bounds[g][1] for g in free}
    fl.update({g: v for g, v in (floor or {}).items() if g in fl and 0 < v < tp.bounds[g][1]})
    if "Tf" in fl:
        fl["Tf"] = min(0.1 * tp.base.Ts, tp.bounds["Tf"][1])
    lo = np.array([max(tp.bounds[g][0], fl[g]) for g in free])
    hi = np.array([tp.bounds[g][1] for g in free])
    m = int(math.ceil(math.log2(max(n, 2))))
    X = qmc.Sobol(len(free), seed=seed).random_base2(m)[:n]
    out = []
    for x in X:
        g = {k: tp.bounds[k][0] for k in VARIABLES}
        g.update({k: float(np.exp(np.log(a) + (np.log(b) - np.log(a)) * xi)) for k, a, b, xi in zip(free, lo, hi, x)})
        out.append(g)
    return out


# ------------------------------------------------------------------ batched frequency checks
def _batch_polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise product of polynomials ``a`` (m, p) and ``b`` (q,), descending."""
    m, p = a.shape
    out = np.zeros((m, p + b.size - 1))
    for j, bj in enumerate(b):
        out[:, j:j + p] += bj * a
    return out


def _batch_polyadd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.shape[1], b.shape[1])
    pa, pb = np.zeros((a.shape[0], n)), np.zeros((b.shape[0], n))  # each padded with leading zeros
    pa[:, n - a.shape[1]:] = a
    pb[:, n - b.shape[1]:] = b
    return pa + pb


def _batch_max_root_modulus(c: np.ndarray) -> np.ndarray:
    """Largest root modulus of each row polynomial (descending); inf when degenerate."""
    lead = c[:, 0]
    out = np.full(c.shape[0], math.inf)
    ok = np.abs(lead) > 1e-12 * np.max(np.abs(c), axis=1)
    if not np.any(ok):
        return out
    cn = c[ok, 1:] / lead[ok, None]
    n = cn.shape[1]
    comp = np.zeros((cn.shape[0], n, n))
    comp[:, 0, :] = -cn
    if n > 1:
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    with np.errstate(all="ignore"):
        r = np.abs(np.linalg.eigvals(comp)).max(axis=1) if n else np.zeros(cn.shape[0])
    out[ok] = np.where(np.isfinite(r), r, math.inf)
    return out


@lru_cache(maxsize=4)
def _prefilter_grid(n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """The prefilter's frequencies (log-spaced, dense near Nyquist, and uniform: the
    drive-noise quadrature's mid band) and ``[z^2; z; 1]`` on them (read-only)."""
    th = np.unique(np.r_[np.geomspace(1e-5, math.pi * (1 - 1e-4), n), math.pi - np.geomspace(1e-5, 0.3, n // 6),
                         np.linspace(0.0, math.pi, n // 2 + 1)[1:-1]])
    z = np.exp(1j * th)
    zp = np.vstack([z * z, z, np.ones_like(z)])
    for a in (th, zp):
        a.setflags(write=False)
    return th, zp


#: Light plant modes (damping ratio below this) get a dense grid of their own in the prefilter.
LIGHT_DAMPING = 0.2
#: Points of that grid, and its half-width in units of the mode's decay rate per sample.
N_MODE_GRID, MODE_GRID_HALFWIDTH = 64, 10.0


@lru_cache(maxsize=32)
def _mode_grid(dens: tuple[tuple[float, ...], ...]) -> tuple[np.ndarray, np.ndarray]:
    """``(theta, [z^2; z; 1])`` densely around each light mode of the plants (denominators
    ``dens``): a pole ``exp(-sigma + j theta0)`` with damping ratio below :data:`LIGHT_DAMPING`
    gets :data:`N_MODE_GRID` points over ``theta0 +- MODE_GRID_HALFWIDTH sigma``, so that the
    fast phase swing of a resonance, over a band of relative width ``2 zeta``, is not stepped over."""
    th = []
    for den in dens:
        for p in np.roots(den):
            if p.imag <= 0 or abs(p) >= 1.0 or abs(p) == 0.0:
                continue
            sigma, th0 = -math.log(abs(p)), math.atan2(p.imag, p.real)
            if sigma / math.hypot(sigma, th0) < LIGHT_DAMPING:
                w = MODE_GRID_HALFWIDTH * sigma
                th.append(np.linspace(max(th0 - w, 1e-6), min(th0 + w, math.pi * (1 - 1e-6)), N_MODE_GRID))
    th = np.unique(np.concatenate(th)) if th else np.zeros(0)
    z = np.exp(1j * th)
    return th, np.vstack([z * z, z, np.ones_like(z)])


def has_light_mode(tp: TuningProblem) -> bool:
    """Whether a plant of ``tp`` has a mode with damping ratio below :data:`LIGHT_DAMPING`."""
    dens = tuple(tuple(float(v) for v in np.asarray(p.tf_num_den()[1], float)) for p in tp.plants)
    return _mode_grid(dens)[0].size > 0


def _grid_for(tp: TuningProblem) -> tuple[np.ndarray, np.ndarray]:
    """The prefilter's grid for ``tp``'s plants: :func:`_prefilter_grid` and their light modes'."""
    th, zp = _prefilter_grid()
    dens = tuple(tuple(float(v) for v in np.asarray(p.tf_num_den()[1], float)) for p in tp.plants)
    mth, mzp = _mode_grid(dens)
    if mth.size == 0:
        return th, zp
    order = np.argsort(np.r_[th, mth], kind="stable")
    return np.r_[th, mth][order], np.hstack([zp, mzp])[:, order]


def frequency_prefilter(tp: TuningProblem, G: np.ndarray, pm_tol_deg: float = PREFILTER_PM_TOL_DEG) -> np.ndarray:
    """Necessary frequency-domain conditions for every row of ``G`` (m x 7: the
    :data:`VARIABLES` in order) at once.

    Returns a boolean mask: False where a design certainly (stability, with 0 ... d
    samples of delay; Ms, Mt, ``max |KS|``, whose grid maxima are lower bounds) or
    almost certainly (PM at a grid crossover, interpolated linearly in ``log |L|`` between
    the two grid points around it, short by more than ``pm_tol_deg``, default
    :data:`PREFILTER_PM_TOL_DEG`) fails.  True does not mean feasible.  The grid is dense
    around the plants' light modes (:func:`_mode_grid`).
    """
    G = np.atleast_2d(np.asarray(G, float))
    cons = tp.constraints
    co = law_coefficients(tp.base, Kp=G[:, 0], Ki=G[:, 1], Kd=G[:, 2], Ka=G[:, 3], Tf=G[:, 4])
    nc, dc = controller_polynomials(co)
    direct = np.broadcast_to(np.asarray(co.kp + co.beta, float), G.shape[:1])
    dm = int(cons.get("delay_margin_samples") or 0)
    idx = np.arange(G.shape[0])  # each test runs on the rows every earlier one passed
    plants = []
    for plant in tp.plants:  # the polynomial tests first: the grid's are asked of the rows that pass them
        npl, dpl = (np.asarray(v, float) for v in plant.tf_num_den())
        npl, dpl = npl / dpl[0], dpl / dpl[0]
        plants.append((plant, npl, dpl))
        idx = idx[1.0 + direct[idx] * npl[0] > 0]  # a well-posed algebraic loop
        for d in range(dm + 1):
            if not idx.size:
                break
            ncp = _batch_polymul(nc[idx], npl)
            dcp = _batch_polymul(dc[idx], np.r_[dpl, np.zeros(d)])
            idx = idx[_batch_max_root_modulus(_batch_polyadd(dcp, ncp)) < 1.0 + 1e-7]
    th, zp = _grid_for(tp)
    z = zp[1]
    pm_min = float(cons["pm_deg"]) - pm_tol_deg
    for plant, npl, dpl in plants:
        if not idx.size:
            break
        # elementwise, not a matrix product: a BLAS call this small costs more in thread start-up
        Nc = nc[idx, 0:1] * zp[0] + nc[idx, 1:2] * zp[1] + nc[idx, 2:3] * zp[2]
        Dc = dc[idx, 0:1] * zp[0] + dc[idx, 1:2] * zp[1] + dc[idx, 2:3] * zp[2]
        keep = np.ones(idx.size, bool)
        P = np.polyval(npl, z) / np.polyval(dpl, z)
        with np.errstate(all="ignore"):
            C = Nc / Dc
            L = C * P[None, :]
            S = 1.0 / (1.0 + L)
            for key, mag in (("ms_max", S), ("mt_max", L * S), ("noise_gain_max", C * S)):
                if cons.get(key) is not None:
                    peak = np.nanmax(np.abs(mag), axis=1)
                    lim = float(cons[key])
                    keep &= ~(peak > lim + REL_TOL * max(1.0, lim))  # verify_design's tolerance
            if cons.get("drive_noise_rms") is not None:
                wn, wd = noise_shaping_of(plant, dpl, tp.noise_source)
                W = np.polyval(wn, z) / np.polyval(wd, z)
                ks2 = np.abs(Nc * W[None, :] / (Dc * np.polyval(dpl, z)[None, :] + Nc * np.polyval(npl, z)[None, :])) ** 2
                h2 = np.sqrt(np.sum(0.5 * (ks2[:, 1:] + ks2[:, :-1]) * np.diff(th), axis=1) / math.pi)
                keep &= ~(tp.noise_std * h2 > PREFILTER_NOISE_FACTOR * float(cons["drive_noise_rms"]))
            a = np.log(np.abs(L))
        # the PM (margins.py's, 180 - |phase|) at each grid crossover only, interpolated between its two points
        row, col = np.nonzero(np.signbit(a[:, :-1]) != np.signbit(a[:, 1:]))
        if row.size:
            a0, a1 = a[row, col], a[row, col + 1]
            p0 = 180.0 - np.abs(np.degrees(np.angle(L[row, col])))
            p1 = 180.0 - np.abs(np.degrees(np.angle(L[row, col + 1])))
            with np.errstate(all="ignore"):
                w = np.clip(a0 / (a0 - a1), 0.0, 1.0)
                pm_at = np.where(np.abs(p1 - p0) < 90.0, p0 + w * (p1 - p0), np.maximum(p0, p1))  # across a wrap: the larger
            keep[row[pm_at < pm_min]] = False
        idx = idx[keep]
    ok = np.zeros(G.shape[0], bool)
    ok[idx] = True
    return ok


# ------------------------------------------------------------------ the screen
class Screen:
    """Exact screening of candidate gains: CasADi exact simulation and ``margins.py``."""

    def __init__(self, tp: TuningProblem):
        self.tp = tp
        self.sim = ExactSimulator(tp)

    @staticmethod
    def design_key(design) -> tuple[float, ...]:
        """What every memo of a screen is keyed by: the values of :data:`VARIABLES`, in order,
        of ``design`` (a :class:`~eapopt.loop.pid.PID` of the screen's problem, or a mapping
        holding every variable)."""
        if isinstance(design, Mapping):
            return tuple(float(design[k]) for k in VARIABLES)
        return tuple(float(getattr(design, k)) for k in VARIABLES)

    @staticmethod
    def loop_key(pid) -> tuple:
        """What the linear loop of ``pid`` depends on (its margins, the well-posedness of the
        algebraic loop, the noise gain): the coefficients of C(z) and the gains of its direct
        feedthrough.  The anti-windup gain (active in saturation only) and the set-point
        weights (on the reference path only) are not in it: designs that differ in those
        alone share their margins."""
        num, den = pid.tf_num_den()
        return tuple(num.tolist()), tuple(den.tolist()), float(pid.Kp), float(pid.Kd), float(pid.Tf)

    def _memo(self, name: str, size: int | None = None) -> dict:
        """The memo ``name``, created on first use (a screen made without ``__init__``, for its
        margins only, gets one too), started afresh beyond ``size`` entries (default
        :data:`MEMO_SIZE`)."""
        memo = self.__dict__.get(name)
        if memo is None or len(memo) > (MEMO_SIZE if size is None else size):
            memo = self.__dict__[name] = {}
        return memo

    def sim_result(self, ip: int, js: int, pid) -> SimResult:
        """:func:`eapopt.loop.simulation.simulate`'s result for ``pid`` on plant ``ip``,
        scenario ``js``, computed by the CasADi exact loop (same numbers, tested)."""
        sc = self.tp.scenarios[js]
        y, u, usat, integ = self._simulate({k: getattr(pid, k) for k in VARIABLES}, ip, js)
        return SimResult(t=sc.t, r=sc.r, y=y, ym=y, u=u, usat=usat, e=sc.r - y, integrator=integ,
                         design=pid, Ts=self.tp.base.Ts, name=sc.name)

    def _simulate(self, gains: Mapping[str, float], ip: int, js: int) -> np.ndarray:
        """:meth:`ExactSimulator.simulate` over the whole scenario, remembered per design
        (scoring and verifying a design simulate it once); the arrays are read-only."""
        key = (ip, js, self.design_key(self.tp.complete(gains)))
        memo = self._memo("_sims", TRAJECTORY_MEMO_SIZE)
        if key not in memo:
            self._remember_sim(key, self.sim.simulate(gains, ip, js))
        return memo[key]

    def _remember_sim(self, key: tuple, Y: np.ndarray) -> None:
        """Enter a whole-scenario trajectory ``Y`` under ``key`` (plant, scenario, :meth:`design_key`), read-only."""
        Y.flags.writeable = False
        self._memo("_sims", TRAJECTORY_MEMO_SIZE)[key] = Y

    def verified(self, pid) -> tuple:
        """:func:`eapopt.tuning.constraints.verify_design` of ``pid`` on the search's grid
        (:data:`FAST_GRID`) with this screen's simulations and margins, remembered per design
        (the search verifies some designs more than once)."""
        memo = self._memo("_verified", TRAJECTORY_MEMO_SIZE)
        key = self.design_key(pid)
        if key not in memo:
            memo[key] = verify_design(self.tp, pid, FAST_GRID, self.sim_result, self.plant_margins)
        return memo[key]

    def plant_margins(self, ip: int, pid) -> Margins:
        """``margins.py``'s margins of ``pid`` on plant ``ip`` on the search's grid
        (:data:`FAST_GRID`), remembered per linear loop (:meth:`loop_key`): the margin check
        of a design and its verification on that grid compute them once, and designs that
        differ only in the anti-windup gain or the set-point weights share them."""
        memo = self._memo("_plant_margins")
        key = (ip, self.loop_key(pid))
        if key not in memo:
            memo[key] = margins(self.tp.plants[ip], pid, n_grid=FAST_GRID)
        return memo[key]

    def margins_ok(self, gains: Mapping[str, float]) -> bool:
        """The frequency-domain constraints (PM at every crossover, ...) on every plant
        (remembered per design: the searches ask again about the designs they return to; and
        per linear loop, :meth:`loop_key`: they depend on nothing else)."""
        key = self.design_key(self.tp.clipped(gains))
        memo = self._memo("_margins")
        if key not in memo:
            pid = self.tp.design(gains=gains)
            loops = self._memo("_loop_margins_ok")
            lkey = self.loop_key(pid)
            if lkey not in loops:
                loops[lkey] = self._margins_ok(pid)
            memo[key] = loops[lkey]
        return memo[key]

    def _margins_ok(self, pid) -> bool:
        for ip, plant in enumerate(self.tp.plants):
            try:
                mg = self.plant_margins(ip, pid)
            except Exception:  # noqa: BLE001 - a design margins.py cannot analyse is not a start
                return False
            if not freq_ok(self.tp, plant, pid, mg):
                return False
        return True

    def score(self, gains: Mapping[str, float], check: bool = True) -> tuple[bool, float]:
        """(feasible-so-far, exact objective) of one design, over the full scenarios; the
        objective is inf when a step (or load step) ends outside its band, as verification
        would find (:func:`_smooth_value`)."""
        tp = self.tp
        if check and not self.margins_ok(gains):
            return False, math.inf
        pid = tp.design(gains=gains)
        g = {k: getattr(pid, k) for k in VARIABLES}
        worst = []
        for ip in range(len(tp.plants)):
            vals = []
            for js, sc in enumerate(tp.scenarios):
                Y = self._simulate(g, ip, js)
                if not np.all(np.isfinite(Y)):
                    return False, math.inf
                vals.append(_smooth_value(tp, js, Y, sc.n))
            worst.append(max(vals) if tp.aggregate == "worst" else sum(vals))
        return True, _aggregate_plants(tp, worst)

    def batch_values(self, G: np.ndarray, short: bool = True, tiebreak: bool = False) -> np.ndarray:
        """Exact objective of every row of ``G``; single-step scenarios over a shortened
        horizon when ``short`` (a point not settled by then scores inf).

        ``tiebreak`` (exact settling): each settling index ``k`` scores
        ``(k + t / (1 + t)) Ts`` with ``t = |e[k - 1]| / halfwidth - 1`` the violation of the
        last sample outside the band, so that within a plateau of ``k`` the design closer to
        settling one sample sooner ranks first (the local search of :mod:`.polish` needs it).
        Each row's value is remembered: a design asked about again is not simulated again."""
        G = np.atleast_2d(np.asarray(G, float))
        memo = self._memo("_values")
        keys = [(short, tiebreak, tuple(row)) for row in G.tolist()]
        todo: dict = {}
        for i, key in enumerate(keys):
            if key not in memo and key not in todo:
                todo[key] = i
        if todo:
            for key, v in zip(todo, self._batch_values(G[list(todo.values())], short, tiebreak)):
                memo[key] = float(v)
        return np.array([memo[key] for key in keys], float)

    def settling_lower_bounds(self, G: np.ndarray, horizon: int, tiebreak: bool = False) -> np.ndarray:
        """Lower bounds of :meth:`batch_values` ``(G, short=False, tiebreak)`` of every row of
        ``G`` from the first ``horizon`` samples of each scenario alone (exact settling only).

        A sample ``j`` samples into a segment outside its band (by more than
        :data:`BAND_ROUNDING` of it: the round-off of a shorter simulation) puts the segment's
        settling index at ``j + 1`` or later; with the tie-breaker, the last such sample of the
        prefix, outside by ``t`` half-widths, bounds the value by ``(j + 1 + t / (1 + t)) Ts``
        (less the same rounding): the whole record's last sample outside is that one or a later
        one, which scores at least a sample more.  A response not finite there never settles (inf).
        The bounds aggregate over scenarios and plants as the values do (max, sum or mean of
        values that are never negative).  A prefix of a few settling times costs a fraction
        of the whole record, and a design it shows to settle later than a threshold need not
        be simulated whole."""
        tp = self.tp
        if not tp.exact_settling:
            raise ValueError("settling_lower_bounds: the objective is not an exact settling time")
        G = np.atleast_2d(np.asarray(G, float))
        m = G.shape[0]
        per_plant = np.zeros((len(tp.plants), m))
        for ip in range(len(tp.plants)):
            per_sc = np.zeros((len(tp.scenarios), m))
            for js, sc in enumerate(tp.scenarios):
                H = int(min(max(horizon, 1), sc.n))
                Y = self.sim.simulate_batch(G, ip, js, H)
                v = np.zeros(m)
                for k0, k1, half in tp.segments(js):
                    if k0 >= H:
                        continue
                    k1 = min(k1, H)
                    err = np.abs(sc.r[k0:k1][None, :] - Y[:, 0, k0:k1])
                    out = err > half * (1.0 + BAND_ROUNDING)
                    after_last = np.where(out.any(axis=1), (k1 - k0) - np.argmax(out[:, ::-1], axis=1), 0)
                    k = after_last.astype(float)
                    if tiebreak:
                        t = err[np.arange(m), np.maximum(after_last - 1, 0)] / half - 1.0
                        frac = np.maximum(t, 0.0) / (1.0 + np.maximum(t, 0.0)) - BAND_ROUNDING
                        k = k + np.where(after_last > 0, np.maximum(frac, 0.0), 0.0)
                    v = np.maximum(v, k * tp.base.Ts)
                per_sc[js] = np.where(np.all(np.isfinite(Y), axis=(1, 2)), v, math.inf)
            per_plant[ip] = per_sc.max(axis=0) if tp.aggregate == "worst" else per_sc.sum(axis=0)
        if tp.robust_aggregate == "worst":
            return per_plant.max(axis=0)
        return per_plant.mean(axis=0)

    def _batch_values(self, G: np.ndarray, short: bool, tiebreak: bool) -> np.ndarray:
        tp = self.tp
        m = G.shape[0]
        per_plant = np.zeros((len(tp.plants), m))
        for ip in range(len(tp.plants)):
            per_sc = np.zeros((len(tp.scenarios), m))
            for js, sc in enumerate(tp.scenarios):
                H = screen_horizon(sc) if short else sc.n
                Y = self.sim.simulate_batch(G, ip, js, H)
                if H == sc.n and m == 1:  # one design over the whole record (a move the pattern search
                    # may take): the same numbers as _simulate's, which scoring and verifying it ask for
                    self._remember_sim((ip, js, tuple(G[0].tolist())), Y[0].copy())
                finite = np.all(np.isfinite(Y), axis=(1, 2))
                if tp.exact_settling:
                    v = np.zeros(m)
                    for k0, k1, half in tp.segments(js):
                        if k0 >= H:
                            continue
                        k1 = min(k1, H)
                        err = sc.r[k0:k1][None, :] - Y[:, 0, k0:k1]
                        idx = settling_indices(err, half)
                        k = idx.astype(float)
                        if tiebreak:
                            last = np.abs(err[np.arange(m), np.maximum(idx - 1, 0)]) / half - 1.0
                            k = k + np.where(idx > 0, np.maximum(last, 0.0) / (1.0 + np.maximum(last, 0.0)), 0.0)
                        v = np.maximum(v, np.where(idx >= 0, k * tp.base.Ts, math.inf))
                else:
                    v = _batch_smooth(tp, js, Y, H)
                per_sc[js] = np.where(finite, v, math.inf)
            per_plant[ip] = per_sc.max(axis=0) if tp.aggregate == "worst" else per_sc.sum(axis=0)
        if tp.robust_aggregate == "worst":
            return per_plant.max(axis=0)
        return per_plant.mean(axis=0)


#: A sample counts as outside its band in :meth:`Screen.settling_lower_bounds` when it lies
#: beyond the band by more than this fraction of its half-width.
BAND_ROUNDING = 1e-9
#: Designs a screen remembers (values and margin verdicts), at most; then it starts afresh.
MEMO_SIZE = 200_000
#: Designs whose whole-scenario trajectories (and verifications, which hold them) a screen
#: remembers, at most: a design is scored and verified soon after it is found.
TRAJECTORY_MEMO_SIZE = 16

#: The objectives :func:`_batch_smooth` evaluates on a whole batch (the others one by one).
_BATCHED = {"iae", "ise", "itae", "iae-load", "effort"}


def _batch_smooth(tp: TuningProblem, js: int, Y: np.ndarray, H: int) -> np.ndarray:
    """:func:`_smooth_value` of every response of the batch ``Y`` (m, 4, H) at once: the
    same sums as :mod:`eapopt.loop.metrics` (``Ts sum |e|``, ``Ts sum e^2``, ``Ts sum (t - t0)|e|``
    per segment, ``Ts sum |usat|``), inf where a segment ends outside its band."""
    m = Y.shape[0]
    sc = tp.scenarios[js]
    if not set(tp.weights) <= _BATCHED:
        return np.array([_smooth_value(tp, js, Y[i], H) if np.all(np.isfinite(Y[i])) else math.inf
                         for i in range(m)])
    Ts = tp.base.Ts
    r = sc.r[:H]
    e = r[None, :] - Y[:, 0, :H]
    v = np.zeros(m)
    ok = np.all(np.isfinite(Y), axis=(1, 2))
    for k0, k1, half in tp.segments(js):
        if k0 >= H:
            continue
        k1 = min(k1, H)
        seg = e[:, k0:k1]
        ok &= np.abs(seg[:, -1]) <= half
        a = np.abs(seg)
        for name, w in tp.weights.items():
            if name == "effort" or (name == "iae-load") != sc.at_setpoint:
                continue
            if name in ("iae", "iae-load"):
                v += w * Ts * a.sum(axis=1)
            elif name == "ise":
                v += w * Ts * (seg * seg).sum(axis=1)
            elif name == "itae":
                v += w * Ts * (a * (Ts * np.arange(k1 - k0))[None, :]).sum(axis=1)
    if "effort" in tp.weights:
        v += tp.weights["effort"] * Ts * np.abs(Y[:, 2, :H]).sum(axis=1)
    with np.errstate(invalid="ignore"):
        return np.where(ok, v, math.inf)


def _smooth_value(tp: TuningProblem, js: int, Y: np.ndarray, H: int) -> float:
    """Exact (weighted) objective of one simulated response; inf when a step ends outside
    the band (verification would reject it: no zero steady-state error), so that a design
    too sluggish to reach the reference cannot rank first on overshoot or effort."""
    sc = tp.scenarios[js]
    ms = scenario_metrics(tp, js, sc.t[:H], sc.r[:H], Y[0], usat=Y[2], u=Y[1])
    half = [m.halfwidth if sc.at_setpoint else tp.band * abs(m.step) for m in ms]
    if any(abs(m.steady_state_error) > h for m, h in zip(ms, half)):
        return math.inf
    return float(weighted_value(tp, ms, Y[2], sc.at_setpoint))


def _aggregate_plants(tp: TuningProblem, vals: Sequence[float]) -> float:
    return float(max(vals) if tp.robust_aggregate == "worst" else np.mean(vals))


def screen_horizon(sc) -> int:
    """Samples simulated when screening a single-step (or single-load) scenario (a quarter
    of it, at least 500 samples after the step); others are simulated whole."""
    segs = sc.loads if sc.at_setpoint else sc.steps
    if len(segs) != 1:
        return sc.n
    return int(min(sc.n, segs[0][0] + max(500, sc.n // 4)))


@dataclass(frozen=True)
class ScreenedPoint:
    """A screened start: label, gains, whether its exact margins were checked and hold, value,
    and whether it met the batched necessary frequency conditions (False, unchecked, for a
    point after the first that did not settle over the screening horizon)."""

    label: str
    gains: dict
    feasible: bool
    value: float
    prefilter: bool = True


def screen_points(screen: Screen, points: Sequence[tuple[str, dict]], n_feasible: int) -> list[ScreenedPoint]:
    """Score every point, then check exact margins in order of score (the first point, the
    paper design when it applies, always) until ``n_feasible`` further feasible points are known.  Points
    whose margins were not checked, or failed, are marked not feasible.  The points are scored
    over the whole scenarios when at most ``n_feasible`` of them settle within the shortened
    horizon and meet the necessary frequency conditions (slow designs)."""
    tp = screen.tp
    labels = [lab for lab, _ in points]
    gains = [tp.clipped(g) for _, g in points]  # clipped into the bounds, completed
    G = np.array([[g[k] for k in VARIABLES] for g in gains])
    vals = screen.batch_values(G, short=True)
    pre = np.zeros(len(points), bool)  # asked of the points that settle (and the first) only: the others are not used
    asked = np.zeros(len(points), bool)

    def prefilter_settled():
        ask = np.isfinite(vals) & ~asked
        ask[0] |= not asked[0]
        if ask.any():
            pre[ask] = frequency_prefilter(tp, G[ask])
            asked[ask] = True

    prefilter_settled()
    if np.count_nonzero(np.isfinite(vals) & pre) <= n_feasible:  # slow designs: screen whole scenarios
        vals = screen.batch_values(G, short=False)
        prefilter_settled()
    feas = np.zeros(len(points), bool)
    n_ok = 0
    for i in [0] + sorted(range(1, len(points)), key=lambda j: vals[j]):
        if i and (not math.isfinite(vals[i]) or n_ok >= max(1, n_feasible)):
            break
        if i and not pre[i]:
            continue
        if i == 0 and not math.isfinite(vals[i]):  # the first point (a previous optimum) may settle later
            vals[i] = screen.score(gains[i], check=False)[1]
        feas[i] = bool(math.isfinite(vals[i]) and screen.margins_ok(gains[i]))
        if feas[i]:
            short = vals[i]
            vals[i] = screen.score(gains[i], check=False)[1]  # over the whole record
            # a point that leaves the band after the short horizon was ranked too well:
            # it stays a candidate, with its true value, but does not end the search (a
            # smooth objective grows over the whole record anyway: only its finiteness counts)
            settled = vals[i] <= short + 1e-12 if tp.exact_settling else math.isfinite(vals[i])
            n_ok += int(i != 0 and settled)
    return [ScreenedPoint(lab, g, bool(f), float(v), bool(ok)) for lab, g, f, v, ok in zip(labels, gains, feas, vals, pre)]


def penalised_objective(tp: TuningProblem, bounded: bool = False, tol_scale: float = 1.0):
    """The exact objective with an exact-constraint penalty, on scaled gains: the scipy
    baseline's objective (``100 + violation`` when a constraint fails, 50 when the design
    never settles).

    ``bounded=True`` maps a feasible value ``v`` to ``v / (1 + v)`` (the same order, below 1),
    a design that never settles to 1.5 and a violation to ``2 + violation``, so that every
    feasible design ranks before every infeasible one whatever the objective's magnitude
    (a settling time of minutes, an IAE of thousands); differential evolution's selection
    only compares values, so the map changes nothing else.  ``tol_scale`` scales the
    constraints' tolerances (:func:`freq_violation`)."""
    screen = Screen(tp)
    infeasible, unsettled = (2.0, 1.5) if bounded else (100.0, 50.0)

    def f(xs) -> float:
        pid = tp.design(xs)
        viol = 0.0
        for plant in tp.plants:
            try:
                mg = margins(plant, pid, n_grid=FAST_GRID)
            except Exception:  # noqa: BLE001
                return 1e6
            viol += freq_violation(tp, plant, pid, mg, tol_scale)
        if viol > 0:
            return infeasible + viol
        _ok, val = screen.score(tp.gains(xs), check=False)
        if not math.isfinite(val):
            return unsettled
        return val / (1.0 + val) if bounded else val

    return f
