"""Independent check of a physical-limit claim: the fastest 2 % settling of a step on a model
within drive limits, by scipy's linprog (HiGHS) over every input sequence.

python notes/usertest_lp_check.py MODEL.json STEP U_MIN U_MAX DURATION_S K1 K2 ...
prints, for each settling index K (samples), whether some input within [U_MIN, U_MAX] keeps
the output within 2 % of STEP from sample K to the end of the horizon.
"""
import json
import sys

import numpy as np
from scipy import optimize, signal


def impulse(model, n):
    B, F, nk = np.array(model["B"]), np.array(model["F"]), model["nk"]
    num = np.concatenate([np.zeros(nk), B])
    x = np.zeros(n)
    x[0] = 1.0
    return signal.lfilter(num, F, x)


def feasible(h, step, lo, hi, K, n):
    # y = T u, T lower-triangular Toeplitz of the impulse response
    from scipy.linalg import toeplitz
    T = toeplitz(h[:n], np.zeros(n))
    A = T[K:]
    b_hi = np.full(n - K, step * 1.02)
    b_lo = np.full(n - K, step * 0.98)
    res = optimize.linprog(np.zeros(n), A_ub=np.vstack([A, -A]), b_ub=np.concatenate([b_hi, -b_lo]),
                           bounds=[(lo, hi)] * n, method="highs")
    return res.status


if __name__ == "__main__":
    m = json.load(open(sys.argv[1]))
    step, lo, hi, dur = map(float, sys.argv[2:6])
    n = int(round(dur / m["Ts"]))
    h = impulse(m, n)
    for K in map(int, sys.argv[6:]):
        st = feasible(h, step, lo, hi, K, n)
        print(f"K = {K} ({K * m['Ts']:.4g} s): {'feasible' if st == 0 else 'infeasible' if st == 2 else st}")
