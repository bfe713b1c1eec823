"""The identification study set (tests/benchmarks/bench_ident_study.py and the slow tests).

* ``armax``: the paper's plant, eq. (3), driven by the paper's chirp as described (0.01-1 Hz, 7 V,
  30 s at 250 Hz, no converter quantisation) with coloured ARMAX noise ``C(q)/A(q) e``, C with
  roots 0.9, 0.8 and -0.5 (inside the unit circle), e white with the given standard deviation
  (1.5e-3 and 5e-3 mm);
* ``rig``: the same chirp through the paper's virtual rig (``eapopt.study.paper_rig``: white sensor
  noise 10 um, 5 um resolution, 16-bit converters): output-error noise;
* ``rig-broadband``: the rig driven by ``eapopt experiment``'s PRBS over 0.05-100 Hz;
* unlike the paper's plant (``other``): a lightly damped resonance, a delay of 2 and of 3
  samples, a non-minimum-phase zero and an integrator, each with ARMAX noise and an input that
  excites its dynamics.

Each case carries the true parameters (ARMAX form) and the noise-free validation input with steps
(the paper's 0, +3, -3, 0 V held 1, 10, 10, 9 s, or a scaled staircase for the other plants).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import cont2discrete, lfilter

import eapopt as ea
from eapopt.data import signals as sg
from eapopt.identification import fit, nrmse_fit
from eapopt.identification.experiment import design_experiment
from eapopt.study import paper_model, paper_rig

C_ROOTS = (0.9, 0.8, -0.5)


@dataclass
class Case:
    group: str
    seed: int
    data: ea.IOData
    truth: ea.PolynomialModel  # ARMAX form: the true B/A and the noise C/A
    orders: tuple
    u_val: np.ndarray  # noise-free validation input (steps)


def _paper_inputs():
    m = paper_model()
    _, u = sg.chirp(0.01, 1.0, 30.0, m.Ts, 7.0)
    _, us = sg.steps((0.0, 3.0, -3.0, 0.0), (1.0, 10.0, 10.0, 9.0), m.Ts)
    return m, u, us


def armax_case(seed: int, sigma: float) -> Case:
    m, u, us = _paper_inputs()
    C = np.real(np.poly(C_ROOTS))
    e = sigma * np.random.default_rng(seed).standard_normal(u.size)
    y = m.simulate(u) + lfilter(C, m.A, e)
    truth = m.replace(C=tuple(C))
    return Case(f"armax {sigma:g}", seed, ea.IOData(t=np.arange(u.size) * m.Ts, u=u, y=y, name=f"armax{sigma:g}-{seed}"),
                truth, (3, 3, 3, 0), us)


def rig_case(seed: int, broadband: bool = False) -> Case:
    m, u, us = _paper_inputs()
    if broadband:
        u = design_experiment((0.05, 100.0), 7.0, 30.0, m.Ts, "prbs", seed=seed).u
    d = paper_rig(m, seed=seed).run_open_loop(u, name=f"rig{'-bb' if broadband else ''}{seed}")
    return Case("rig-broadband" if broadband else "rig", seed, d, m.replace(C=m.A), (3, 3, 3, 0), us)


def _zoh(num, den, Ts):
    b, a, _ = cont2discrete((num, den), Ts, method="zoh")
    b = np.trim_zeros(np.ravel(b), "f")
    return b, np.ravel(a)


def other_case(kind: str, seed: int) -> Case:
    """A plant unlike the paper's, at Ts = 10 ms: ARMAX noise (C = 1 + 0.5 q^-1; e of std 0.05, 0.01 for the
    resonance, whose 1/A would otherwise bury the response), white output noise for the integrator (an
    integrated noise would drift without bound)."""
    Ts, n = 0.01, 4000
    rng = np.random.default_rng(seed)
    if kind == "resonant":  # 2 Hz, zeta 0.05, unit DC gain; a chirp over 0.05-10 Hz
        w = 2 * np.pi * 2.0
        b, a = _zoh([w * w], [1, 2 * 0.05 * w, w * w], Ts)
        nk, u = 1, sg.chirp(0.05, 10.0, n * Ts, Ts, 1.0)[1]
    elif kind in ("delay2", "delay3"):  # first order 0.1 s, 2 or 3 samples of delay; PRBS
        b, a = _zoh([1.0], [0.1, 1.0], Ts)
        nk, u = int(kind[-1]) + 1, design_experiment((0.2, 20.0), 1.0, n * Ts, Ts, "prbs", seed=seed).u
    elif kind == "nmp":  # a zero at z = 1.5, poles 0.8 +- 0.3j; PRBS
        b, a, nk = np.array([0.5, -0.75]), np.real(np.poly([0.8 + 0.3j, 0.8 - 0.3j])), 1
        u = design_experiment((0.2, 40.0), 1.0, n * Ts, Ts, "prbs", seed=seed).u
    elif kind == "integrating":  # 1 / (s (0.05 s + 1)); a zero-mean PRBS
        b, a = _zoh([1.0], [0.05, 1.0, 0.0], Ts)
        nk, u = 1, design_experiment((0.2, 20.0), 1.0, n * Ts, Ts, "prbs", seed=seed).u
    else:
        raise ValueError(kind)
    A = np.asarray(a, float)
    B = np.asarray(b, float)
    C = tuple(A) if kind == "integrating" else (1.0, 0.5)
    truth = ea.PolynomialModel("armax", Ts, A=tuple(A), B=tuple(B), C=C, nk=nk, name=kind)
    y = truth.simulate(u, e=(0.01 if kind == "resonant" else 0.05) * rng.standard_normal(u.size))
    if kind == "integrating":  # a doublet: the output ramps up and comes back
        _, us = sg.steps((0.0, 1.0, -1.0, 0.0), 0.5, Ts)
    else:
        _, us = sg.steps((0.0, 1.0, -1.0, 0.0), 2.0, Ts)
    orders = (A.size - 1, B.size, len(C) - 1, nk)
    return Case(f"other {kind}", seed, ea.IOData(t=np.arange(u.size) * Ts, u=u, y=y, name=f"{kind}-{seed}"), truth,
                orders, us)


def truth_theta(case: Case) -> np.ndarray:
    na, nb, nc, _ = case.orders
    t = case.truth
    return np.r_[np.asarray(t.A)[1:na + 1], np.asarray(t.B)[:nb], np.r_[np.asarray(t.C), np.zeros(nc + 1)][1:nc + 1]]


def noise_free_fit(case: Case, model) -> float:
    """Simulation fit (%) of ``model`` against the true B/A on the validation steps, no noise."""
    with np.errstate(all="ignore"):
        return nrmse_fit(case.truth.simulate(case.u_val), model.simulate(case.u_val))


@dataclass
class Outcome:
    case: Case
    loss0: float  # the truth-started optimum
    nf0: float
    loss: float  # the default fit
    nf: float
    flagged: bool  # the fit says the data cannot separate its minima
    time_s: float
    result: object

    @property
    def rel(self) -> float:
        return self.loss / self.loss0 - 1

    @property
    def success(self) -> bool:
        """Loss at or below the truth-started optimum's (1e-4 relative) and noise-free fit within 1 point."""
        return bool(self.rel <= 1e-4 and self.nf >= self.nf0 - 1.0)


def run_case(case: Case) -> Outcome:
    import time

    r0 = fit(case.data, "armax", case.orders, starts=[truth_theta(case)], n_random=0, diagnostics=False,
             check_excitation=False)
    t0 = time.perf_counter()
    r = fit(case.data, "armax", case.orders)
    dt = time.perf_counter() - t0
    return Outcome(case, r0.loss, noise_free_fit(case, r0.model), r.loss, noise_free_fit(case, r.model),
                   bool(r.starts_disagree), dt, r)


# ------------------------------------------------------------------ the chain
@dataclass
class ChainCheck:
    """A design made on a fitted model, verified on eq. (3) itself."""

    what: str
    produced: bool
    reason: str = ""
    stable: bool = False
    pm_deg: float = float("nan")
    settling_model_s: float = float("nan")
    settling_true_s: float = float("nan")
    warnings: tuple = ()

    @property
    def ok(self) -> bool:
        """Produced, stable on eq. (3) with PM >= 55 deg, settling within 15 % of the model's."""
        s0, s1 = self.settling_model_s, self.settling_true_s
        return bool(self.produced and self.stable and self.pm_deg >= 55.0 and np.isfinite(s1)
                    and abs(s1 - s0) <= 0.15 * s0)


def _verify(what, design, model, prob, warnings=()) -> ChainCheck:
    from eapopt.errors import DesignError
    from eapopt.loop.evaluation import evaluate

    scen = [s for s in prob.scenarios if s.name == "step-0.8mm"]
    try:
        on_model = evaluate(model, design, scen)
        on_true = evaluate(paper_model(), design, scen)
    except DesignError as exc:
        return ChainCheck(what, True, f"verification failed: {exc}", warnings=tuple(warnings))
    mt = on_true.margins
    return ChainCheck(what, True, "", bool(mt.closed_loop_stable), float(mt.phase_margin_deg),
                      float(on_model.scenarios[0].first.settling_time_s),
                      float(on_true.scenarios[0].first.settling_time_s), tuple(warnings))


def chain(data, robust: bool = True) -> tuple[object, list[ChainCheck]]:
    """Fit ``data`` by default, then the paper design, ``tune`` and (when the fit has alternatives) robust
    ``tune`` over them, each verified on eq. (3)."""
    from eapopt._util.resources import problem_file
    from eapopt.errors import EapoptError
    from eapopt.problem.problem_file import load_problem
    from eapopt.study import paper_design
    from eapopt.tuning import tune

    prob = load_problem(problem_file("paper"))
    r = fit(data)
    out = []
    try:
        pd = paper_design(r.model, supported_band_hz=r.excitation.supported_hz)
        out.append(_verify("paper design", pd.pid, r.model, prob, pd.warnings))
    except EapoptError as exc:
        out.append(ChainCheck("paper design", False, str(exc)))
    for label, kw in (("tune", {}), ("robust tune", {"robust": 1 + len(r.alternatives) + 2, "fit": r})):
        if label == "robust tune" and not (robust and r.alternatives):
            continue
        try:
            res = tune(prob, model=r.model, **kw)
            out.append(_verify(label, res.design, r.model, prob) if res.success else
                       ChainCheck(label, False, res.message))
        except EapoptError as exc:
            out.append(ChainCheck(label, False, str(exc)))
    return r, out
