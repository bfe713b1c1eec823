"""Compare your own controller with the paper's, on the paper's model and scenarios.

    python docs/examples/compare_with_paper.py [OUT_DIR]
"""

import sys

import eapopt as ea

out = sys.argv[1] if len(sys.argv) > 1 else "compare-example"
model = ea.paper_model()                                    # eq. (3)
problem = ea.load_problem(ea.default_problem_path("paper"))  # 0.8 mm, 50 um, back-and-forth

paper = ea.design_paper(model, pm_deg=60, Ka=50, u_min=-7, u_max=7)
mine = ea.PID(Kp=0.9, Ki=14.0, Kd=0.0, Ka=80, Ts=0.004, u_min=-7, u_max=7, Tf=0.0, name="my PI")

table = ea.compare([paper, mine], model=model, scenarios=problem.scenarios)
print(table)                       # terminal table: metrics, margins, verified
table.write(out)                   # compare.md, compare.csv and PNG figures
print(f"wrote {out}/")
