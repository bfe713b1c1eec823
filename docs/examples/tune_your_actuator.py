"""Tune PID + anti-windup gains for your actuator by NLP over the saturated step response.

    python docs/examples/tune_your_actuator.py [MODEL.json] [OUT_DIR]

Without a model file it uses the paper's eq. (3). The problem (scenarios, drive limit, PM >= 60
deg, gain bounds) comes from problems/paper.toml; for your own actuator write its own with
`eapopt problem new --model MODEL.json --drive LO HI --step SIZE` (docs/problem-file.md).
"""

import sys
from dataclasses import replace
from pathlib import Path

import eapopt as ea

out = Path(sys.argv[2] if len(sys.argv) > 2 else "tune-example")
out.mkdir(parents=True, exist_ok=True)
problem = ea.load_problem(ea.default_problem_path("paper"))
if len(sys.argv) > 1:
    problem = replace(problem, model=ea.load_model(sys.argv[1]))

tuned = ea.tune(problem, objective="settling")
print(tuned.summary())                      # gains, verified margins and metrics, solver status
if tuned.verified:
    ea.save_design(tuned.design, out / "tuned.json")
    paper = ea.design_paper(problem.model, pm_deg=60, Ka=50, u_min=-7, u_max=7)
    print(ea.compare([paper, tuned], model=problem.model, scenarios=problem.scenarios))
