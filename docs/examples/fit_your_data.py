"""Fit an ARMAX model to your own data file and design the paper's PID from it.

    python docs/examples/fit_your_data.py [DATA.csv] [OUT_DIR]

The CSV needs a header with t,u,y (time in s; units as the header states them, e.g. u_V,y_mm;
other column names: ea.load_data(path, time=..., input=..., output=..., units="V,um")).
Without arguments it uses the embedded (simulated) chirp experiment.  The design below uses the
paper's drive limit and Ka (+-7 V, 50): for another actuator use its own (eapopt problem new).
"""

import sys
from pathlib import Path

import eapopt as ea
from eapopt.identification import default_data_path

path = sys.argv[1] if len(sys.argv) > 1 else default_data_path("eap_chirp.csv")
out = Path(sys.argv[2] if len(sys.argv) > 2 else "fit-example")
out.mkdir(parents=True, exist_ok=True)

data = ea.load_data(path)
est, val = data.split(0.7)                                   # 70 % estimation, 30 % validation
fit = ea.fit(est, structure="armax", orders=(3, 3, 3, 0), validation=val)
print(fit.summary())                                         # coefficients +- std errors, fits, residual tests
ea.save_model(fit.model, out / "model.json", extra=fit.model_json_extra())

try:
    design = ea.design_paper(fit.model, pm_deg=60, Ka=50, u_min=-7, u_max=7)
except ea.DesignError as exc:
    # The eq. (4) derivative has a pole at z = -1, so closed-loop stability hangs on the sign of
    # the model at Nyquist (125 Hz), which a 0.01-1 Hz chirp does not identify: say so, stop.
    print(f"the paper's method does not give a usable design on this model: {exc}")
else:
    print(f"paper design on the fitted model: Kp={design.pid.Kp:.5g} Ki={design.pid.Ki:.5g} "
          f"Kd={design.pid.Kd:.3g}, PM {design.margins.phase_margin_deg:.2f} deg")
    ea.save_design(design.pid, out / "design.json")
