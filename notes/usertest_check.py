"""Independent checks of an eapopt design on the TRUE plant (not the fitted model), without eapopt.

python notes/usertest_check.py PLANT DESIGN.json CDIR setpoint_abs [load load_t duration]

PLANT is p1, p2 or p3 of notes/usertest_plants.py (truth.json in the data folder, default /tmp/usertest).
Compiles CDIR/eapopt_pid.c with cc into a shared library, closes the loop through ctypes around the
true continuous plant (simulated on a fine ZOH grid with its delay, starting at rest at its operating
point), prints overshoot, 2 % settling, rise, the drive range and the load step's peak deviation and
final error; and the margins of the design's C(z) (built here from Kp, Ki, Kd, Tf) on the true
plant's ZOH model with python-control.
"""
import ctypes
import json
import subprocess
import sys
from pathlib import Path

import control as ct
import numpy as np
from scipy import signal

DATA = Path("/tmp/usertest")


def lib(cdir):
    so = Path(cdir) / "libpid.so"
    subprocess.run(["cc", "-O2", "-std=c99", "-shared", "-fPIC", "-o", str(so), str(Path(cdir) / "eapopt_pid.c"),
                    "-lm"], check=True)
    L = ctypes.CDLL(str(so))
    L.eapopt_pid_step.restype = ctypes.c_double
    L.eapopt_pid_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]
    L.eapopt_pid_start.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_double]
    return L


class Plant:
    """The true plant on a fine grid: state-space ZOH at h = Ts/fine, input delayed by delay."""

    def __init__(self, tr, fine=40):
        self.Ts, self.fine = tr["Ts"], fine
        h = self.Ts / fine
        A, B, C, D = signal.tf2ss(tr["num"], tr["den"])
        Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), h, method="zoh")
        self.A, self.B, self.C = Ad, Bd[:, 0], Cd[0]
        self.x = np.zeros(len(Ad))
        self.d = int(round(tr.get("delay", 0.0) / h))
        self.buf = [0.0] * self.d
        self.y0, self.u0 = tr.get("y0", 0.0), tr.get("u0", 0.0)

    def y(self):
        return self.y0 + float(self.C @ self.x)

    def hold(self, u):
        for _ in range(self.fine):
            self.buf.append(u - self.u0)
            v = self.buf.pop(0)
            self.x = self.A @ self.x + self.B * v


def run(plant_key, design, cdir, sp, load=None, t_load=None, dur=None):
    tr = json.loads((DATA / "truth.json").read_text())[plant_key]
    d = json.loads(Path(design).read_text())
    L = lib(cdir)
    st = ctypes.create_string_buffer(64)
    Ts = tr["Ts"]
    out = {}
    # step from rest at the truth's operating point
    if tr["den"][-1] == 0:                     # an integrator rests anywhere: start at the design's y0
        tr = dict(tr, y0=d.get("offsets", {}).get("output", 0.0))
    P = Plant(tr)
    L.eapopt_pid_init(st)
    n = int(round((dur or 1.0) / Ts))
    y = np.zeros(n); u = np.zeros(n)
    y_start = P.y()
    for k in range(n):
        y[k] = P.y()
        u[k] = L.eapopt_pid_step(st, sp, y[k])
        P.hold(u[k])
    s = sp - y_start
    err = np.abs(y - sp)
    out_idx = np.nonzero(err > 0.02 * abs(s))[0]
    settle = (out_idx[-1] + 1) * Ts if out_idx.size else 0.0
    if out_idx.size and out_idx[-1] == n - 1:
        settle = float("inf")
    exc = (y - y_start) * np.sign(s)
    ov = 100 * max(0.0, exc.max() - abs(s)) / abs(s)
    i10 = np.argmax(exc >= 0.1 * abs(s)); i90 = np.argmax(exc >= 0.9 * abs(s))
    out["step"] = dict(from_=y_start, overshoot_pct=ov, settling_s=settle, rise_s=(i90 - i10) * Ts,
                       u_low=u.min(), u_high=u.max(), final_err=sp - y[-1])
    if load is not None:
        # the loop at rest at sp: run the step to steady state, then add the load at the input
        P = Plant(tr)
        L.eapopt_pid_init(st)
        for _ in range(int(round(20 * (dur or 1.0) / Ts))):
            P.hold(L.eapopt_pid_step(st, sp, P.y()))
        yl = []; ul = []
        for k in range(int(round(dur / Ts))):
            yv = P.y(); yl.append(yv)
            uv = L.eapopt_pid_step(st, sp, yv); ul.append(uv)
            P.hold(uv + (load if k * Ts >= t_load else 0.0))
        yl = np.array(yl); e = sp - yl
        out["load"] = dict(peak_dev=float(np.abs(e).max()), final_err=float(e[-1]), u_low=min(ul), u_high=max(ul))
    # margins on the true plant's ZOH model (+ its delay as a fractional-delay Pade-free approx:
    # the half-sample delay is represented by sampling the plant at the fine rate)
    Gc = ct.tf(tr["num"], tr["den"])
    if tr.get("delay"):
        Gc = Gc * ct.tf(*ct.pade(tr["delay"], 8))
    Gd = ct.sample_system(Gc, Ts, method="zoh")
    Kp, Ki, Kd, Tf = d["Kp"], d["Ki"], d["Kd"], d.get("Tf", 0.0) or 0.0
    z = ct.tf([1, 0], [1], Ts)
    Cz = Kp + Ki * Ts / (z - 1) + Kd * 2 / (2 * Tf + Ts) * (z - 1) / (z - (2 * Tf - Ts) / (2 * Tf + Ts))
    Lz = Cz * Gd
    f = np.logspace(-3, np.log10(0.5 / Ts * 0.999), 200000)
    w = 2 * np.pi * f
    Lf = Lz(np.exp(1j * w * Ts))
    S = 1 / (1 + Lf)
    cross = np.nonzero(np.diff(np.sign(np.abs(Lf) - 1)))[0]
    pms = [(f[i], 180 - abs(np.degrees(np.angle(Lf[i])))) for i in cross]
    cl = ct.feedback(Lz, 1)
    out["margins"] = dict(pm=min(p for _, p in pms) if pms else None, crossovers=pms, ms=float(np.abs(S).max()),
                          stable=bool(np.all(np.abs(ct.poles(cl)) < 1)))
    return out


if __name__ == "__main__":
    a = sys.argv[1:]
    extra = [float(x) for x in a[4:]]
    res = run(a[0], a[1], a[2], float(a[3]), *extra) if extra else run(a[0], a[1], a[2], float(a[3]))
    for k, v in res.items():
        print(k, v)
