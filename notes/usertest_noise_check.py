"""The rms drive that coloured sensor noise causes, against what eapopt prints (plant 2).

python notes/usertest_noise_check.py MODEL.json DESIGN.json SIGMA_E POLE
(the data's noise is v = e / (1 - POLE q^-1), e white with std SIGMA_E; notes/usertest_plants.py
p2: 0.01 mm, 0.95).  Prints sigma_e ||K S||_2 (what eapopt reports as the drive noise, with the
fitted model's innovation std as "sensor noise"), sigma_e ||K S H||_2 (the rms drive the noise
the data carry causes) and the rms of v.
"""
import json
import sys

import numpy as np

import eapopt as ea

m = ea.load_model(sys.argv[1])
d = json.load(open(sys.argv[2]))
sig, pole = float(sys.argv[3]), float(sys.argv[4])
Ts = m.Ts
Kp, Ki, Kd, Tf = d["Kp"], d["Ki"], d["Kd"], d.get("Tf", 0.0) or 0.0
N = 2**16
w = np.linspace(0, np.pi, N, endpoint=False) + np.pi / N / 2
z = np.exp(1j * w)
C = Kp + Ki * Ts / (z - 1) + Kd * 2 / (2 * Tf + Ts) * (z - 1) / (z - (2 * Tf - Ts) / (2 * Tf + Ts))
G = m.frequency_response(w / (2 * np.pi * Ts))
KS = C / (1 + C * G)
H = 1 / (1 - pole / z)


def h2(X):
    return float(np.sqrt(np.mean(np.abs(X) ** 2)))


print(f"fitted innovation std {np.sqrt(m.noise_variance):.4g}; sigma_e ||KS||_2 = {sig * h2(KS):.4g}; "
      f"sigma_e ||K S H||_2 = {sig * h2(KS * H):.4g}; rms of the output noise v = {sig / np.sqrt(1 - pole**2):.4g}")
