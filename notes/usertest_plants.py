"""Simulated lab records for three newcomer plants (seeded), written as a lab logger would.

python notes/usertest_plants.py OUTDIR   -> OUTDIR/{p1,p2,p3}_{est,val}.csv and truth.json

p1: position stage K/(s (tau s + 1)), K = 25 mm/(V s), tau = 15 ms, Ts = 1 ms;
    logged y in mm with a 3.2 mm sensor offset, u in V with the amplifier's 0.4 V bias
    (the stage is at rest at u = 0.4 V); PRBS +-1 V around the bias; 20 um white sensor noise.
p2: lightly damped stage K wn^2/(s^2 + 2 zeta wn s + wn^2), zeta 0.05, 40 Hz, K = 2 mm/V,
    half-sample (1 ms) input delay, Ts = 2 ms; coloured noise 1/(1 - 0.95 q^-1) e (BJ / ARMAX-AR).
p3: EAP-like strip with creep: K (0.8/(0.05 s + 1) + 0.2/(5 s + 1)), K = 0.3 mm/V, Ts = 4 ms,
    one-sided drive 0..5 V (multisine around 2.5 V after 2 s at rest at 0 V and a 1 s ramp-in).
"""
import json
import sys
from pathlib import Path

import numpy as np
from scipy import signal


def zoh_delayed(num, den, Ts, delay, u, fine=20):
    """Exact-ish: continuous plant driven by the held, delayed u, sampled at Ts (fine ZOH grid)."""
    h = Ts / fine
    sysd = signal.cont2discrete((num, den), h, method="zoh")
    b, a = np.ravel(sysd[0]), np.ravel(sysd[1])
    uf = np.repeat(u, fine)
    d = int(round(delay / h))
    uf = np.concatenate([np.zeros(d), uf[: len(uf) - d]])
    yf = signal.lfilter(b, a, uf)
    return yf[::fine]


def prbs(n, rng, hold):
    x = np.sign(rng.standard_normal(n // hold + 1))
    return np.repeat(x, hold)[:n]


def write(path, t, u, y, header):
    with open(path, "w") as f:
        f.write(header + "\n")
        for ti, ui, yi in zip(t, u, y):
            f.write(f"{ti:.6f},{ui:.6f},{yi:.6f}\n")


def main(out):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    truth = {}
    # ---- p1
    Ts, K, tau, y0, ub = 1e-3, 25.0, 0.015, 3.2, 0.4
    for tag, seed in (("est", 1), ("val", 2)):
        r = np.random.default_rng(seed)
        n = 8000
        du = prbs(n, r, 8) * 1.0
        du -= np.mean(du)              # keep the stage from running off
        # a slow zero-mean correction so the position stays within a few mm
        y = zoh_delayed([K], [tau, 1, 0], Ts, 0.0, du)
        y = y0 + y + 20e-3 * r.standard_normal(n)
        t = np.arange(n) * Ts
        write(out / f"p1_{tag}.csv", t, ub + du, y, "# stage logger 2026-12-25\ntime_s,drive_V,pos_mm")
    truth["p1"] = dict(num=[K], den=[tau, 1, 0], Ts=Ts, y0=y0, u0=ub, units=["V", "mm"])
    # ---- p2
    Ts, K, z, wn = 2e-3, 2.0, 0.05, 2 * np.pi * 40
    for tag, seed in (("est", 3), ("val", 4)):
        r = np.random.default_rng(seed)
        n = 10000
        u = prbs(n, r, 2) * 0.5
        y = zoh_delayed([K * wn**2], [1, 2 * z * wn, wn**2], Ts, Ts / 2, u, fine=40)
        e = 0.01 * r.standard_normal(n)
        v = signal.lfilter([1.0], [1.0, -0.95], e)
        t = np.arange(n) * Ts
        write(out / f"p2_{tag}.csv", t, u, y + v, "time [s],u [V],y [mm]")
    truth["p2"] = dict(num=[K * wn**2], den=[1, 2 * z * wn, wn**2], Ts=Ts, delay=Ts / 2,
                       noise="1/(1-0.95q^-1) e, sigma_e 0.01 mm", units=["V", "mm"])
    # ---- p3
    Ts, K = 4e-3, 0.3
    num = np.polyadd(np.polymul([0.8], [5, 1]), np.polymul([0.2], [0.05, 1])) * K
    den = np.polymul([0.05, 1], [5, 1])
    for tag, seed in (("est", 5), ("val", 6)):
        r = np.random.default_rng(seed)
        n = 15000
        t = np.arange(n) * Ts
        freqs = np.geomspace(0.02, 20, 25)
        ph = r.uniform(0, 2 * np.pi, len(freqs))
        ms = sum(np.sin(2 * np.pi * f * t + p) for f, p in zip(freqs, ph))
        u = np.clip(2.5 + 2.4 * ms / np.max(np.abs(ms)), 0, 5)
        u[:500] = 0.0                                 # 2 s at rest at 0 V, then a 1 s ramp-in
        w = np.clip((np.arange(n) - 500) / 250.0, 0, 1)
        u = w * u
        y = zoh_delayed(num, den, Ts, 0.0, u) + 2e-3 * r.standard_normal(n)
        write(out / f"p3_{tag}.csv", t, u, y, "t_s,drive_V,strain_mm")
    truth["p3"] = dict(num=list(num), den=list(den), Ts=Ts, drive=[0, 5], units=["V", "mm"])
    (out / "truth.json").write_text(json.dumps(truth, indent=1))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/tmp/usertest")
