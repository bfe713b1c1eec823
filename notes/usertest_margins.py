"""Margins of a design JSON on a model JSON with python-control only (C(z) built here).

python notes/usertest_margins.py MODEL.json DESIGN.json
"""
import json
import sys

import control as ct
import numpy as np


def model_tf(m):
    Ts, nk = m["Ts"], m["nk"]
    B = np.array(m["B"])
    den = np.array(m.get("F") or m["A"], dtype=float)
    if m["structure"] == "bj" or m["structure"] == "oe":
        den = np.array(m["F"], dtype=float)
    num = np.concatenate([np.zeros(nk), B])
    n = max(len(num), len(den))
    return ct.tf(np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den))), Ts)


def pid_tf(d, Ts):
    Kp, Ki, Kd, Tf = d["Kp"], d["Ki"], d["Kd"], d.get("Tf", 0.0) or 0.0
    z = ct.tf([1, 0], [1], Ts)
    return Kp + Ki * Ts / (z - 1) + Kd * 2 / (2 * Tf + Ts) * (z - 1) / (z - (2 * Tf - Ts) / (2 * Tf + Ts))


if __name__ == "__main__":
    m = json.load(open(sys.argv[1]))
    d = json.load(open(sys.argv[2]))
    G = model_tf(m)
    L = ct.minreal(pid_tf(d, m["Ts"]) * G, verbose=False)
    f = np.logspace(-4, np.log10(0.5 / m["Ts"] * 0.9999), 400000)
    Lf = L(np.exp(2j * np.pi * f * m["Ts"]))
    cross = np.nonzero(np.diff(np.sign(np.abs(Lf) - 1)))[0]
    pms = [(round(float(f[i]), 4), round(180 - abs(float(np.degrees(np.angle(Lf[i])))), 3)) for i in cross]
    ph = np.nonzero((np.diff(np.sign(np.imag(Lf))) != 0) & (np.real(Lf[:-1]) < 0))[0]
    gms = [(round(float(f[i]), 3), round(-20 * np.log10(abs(Lf[i])), 3)) for i in ph]
    cl = ct.feedback(L, 1)
    print("crossovers (Hz, PM deg):", pms)
    print("phase crossovers (Hz, GM dB):", gms)
    print("Ms:", round(float(np.max(np.abs(1 / (1 + Lf)))), 4), " stable:", bool(np.all(np.abs(ct.poles(cl)) < 1)))
    print("python-control stability_margins:", ct.stability_margins(L))
