"""Two actuators of one's own, simulated independently of eapopt (python-control and numpy), in
absolute units (test helper).

* a thermal stage: a heater driven 0..u_hi V, ``K/(tau s + 1) e^{-dead s}`` degC/V over an ambient
  ``y_rest`` degC, sampled at ``Ts``;
* a voice-coil stage: a coil driven within +-i_max A, ``K w^2/(s^2 + 2 zeta w s + w^2)`` um/A
  about a sensor rest reading ``y_rest`` um, sampled at ``Ts`` with one sample of computation
  delay.

:func:`draw` gives the class's parameters: the nominal ones (``seed=None``) or other members of
the same class (seeded).  :func:`lab_record` is the identification record the lab would log,
:func:`discrete_tf` the exact discretisation (ZOH) of the deviations, from python-control, and
:func:`plant_from_tf` the absolute plant a controller is run against.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

import eapopt as ea

NOMINAL = {
    "thermal": dict(kind="thermal", K=1.5, tau=25.0, dead=2.0, Ts=0.5, u_rest=0.0, y_rest=22.0, lo=0.0, hi=24.0,
                    units=("V", "degC"), sigma=0.05),
    "vcm": dict(kind="vcm", K=50.0, f_hz=80.0, zeta=0.05, Ts=2e-4, delay=1, u_rest=0.0, y_rest=35.0, lo=-2.0,
                hi=2.0, units=("A", "um"), sigma=0.02),
}


def draw(kind: str, seed: int | None = None) -> dict:
    """The nominal stage of ``kind`` (``seed=None``) or another of its class drawn with ``seed``."""
    p = dict(NOMINAL[kind])
    if seed is None:
        return p
    rng = np.random.default_rng(seed)
    if kind == "thermal":
        p.update(K=float(rng.uniform(0.8, 2.5)), tau=float(rng.uniform(15.0, 60.0)),
                 dead=float(0.5 * rng.integers(2, 7)), y_rest=float(rng.uniform(15.0, 30.0)),
                 hi=float(rng.choice([12.0, 24.0, 48.0])))
    else:
        p.update(K=float(rng.uniform(20.0, 80.0)), f_hz=float(rng.uniform(50.0, 150.0)),
                 zeta=float(rng.uniform(0.02, 0.1)), y_rest=float(rng.uniform(-50.0, 50.0)),
                 hi=float(rng.choice([1.0, 2.0, 3.0])))
        p["lo"] = -p["hi"]
    return p


def continuous(p: dict):
    """The continuous plant of the deviations (python-control), without the sampling delay."""
    if p["kind"] == "thermal":
        return ct.tf([p["K"]], [p["tau"], 1.0])
    w = 2 * math.pi * p["f_hz"]
    return ct.tf([p["K"] * w ** 2], [1.0, 2 * p["zeta"] * w, w ** 2])


def delay_samples(p: dict) -> int:
    """Whole samples of delay beyond the ZOH's: the dead time, or the computation delay."""
    return int(round(p["dead"] / p["Ts"])) if p["kind"] == "thermal" else int(p["delay"])


def true_model(p: dict) -> ea.PolynomialModel:
    """The exact discrete model of the deviations (ZOH of :func:`continuous`, plus the delay)."""
    g = ct.sample_system(continuous(p), p["Ts"], "zoh")
    m = ea.PolynomialModel.from_tf(g, name=p["kind"])
    return m.replace(nk=m.nk + delay_samples(p), units=p["units"])


def discrete_tf(p: dict):
    """The plant of the deviations as a python-control discrete transfer function (delay included)."""
    g = ct.sample_system(continuous(p), p["Ts"], "zoh")
    return g * ct.tf([1.0], [1.0] + [0.0] * delay_samples(p), p["Ts"])


def lab_record(p: dict, seed: int = 0, n: int | None = None) -> ea.IOData:
    """An absolute identification record: at rest at ``u_rest`` first, then random levels within
    the drive (thermal: held 8 s; voice coil: a random binary sequence at 40 % of the range, held
    4 samples), measured with white noise ``sigma``."""
    rng = np.random.default_rng(seed)
    Ts = p["Ts"]
    if p["kind"] == "thermal":
        n = n or 2400
        nh, nr = int(round(8.0 / Ts)), int(round(20.0 / Ts))
        u = np.repeat(p["lo"] + (p["hi"] - p["lo"]) * rng.uniform(0.1, 0.9, size=n // nh + 2), nh)[:n]
    else:
        n = n or 8000
        nh, nr = 4, 200
        u = np.repeat(0.4 * p["hi"] * np.sign(rng.standard_normal(n // nh + 2)), nh)[:n]
    u[:nr] = p["u_rest"]
    tout, dy = ct.forced_response(discrete_tf(p), T=np.arange(n) * Ts, U=u - p["u_rest"])
    y = p["y_rest"] + np.asarray(dy) + p["sigma"] * rng.standard_normal(n)
    return ea.IOData(t=np.arange(n) * Ts, u=u, y=y, units=("s",) + tuple(p["units"]), name=p["kind"])


def model_tf(model: ea.PolynomialModel):
    """An OE model's ``z^-nk B(z^-1)/F(z^-1)`` as a python-control discrete transfer function."""
    num = [0.0] * model.nk + [float(b) for b in model.B]
    den = [float(f) for f in model.F]
    n = max(len(num), len(den))
    return ct.tf(num + [0.0] * (n - len(num)), den + [0.0] * (n - len(den)), model.Ts)


def plant_from_tf(g, u_rest: float, y_rest: float, u_start: float | None = None):
    """The absolute plant ``y = y_rest + g (u - u_rest)`` as a state-space recursion (python-control's
    realisation), at rest at ``u_start`` (default ``u_rest``): ``(advance, y_now)``; ``advance(u_abs)``
    applies this sample's drive and returns the next sample's measurement."""
    ss = ct.tf2ss(g)
    A, B, C, D = (np.asarray(v, float) for v in (ss.A, ss.B, ss.C, ss.D))
    assert np.allclose(D, 0.0)
    du = (u_rest if u_start is None else u_start) - u_rest
    x = np.linalg.solve(np.eye(A.shape[0]) - A, B[:, 0] * du)  # the equilibrium at u_start

    def advance(u_abs: float) -> float:
        nonlocal x
        x = A @ x + B[:, 0] * (u_abs - u_rest)
        return y_rest + float(C[0] @ x)

    return advance, y_rest + float(C[0] @ x)
