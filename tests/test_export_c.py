"""The C99 export, compiled with the system C compiler and run against the Python simulation.

A generated harness (plain C + stdio) implements the plant recursion of eq. (3) in
transposed direct form II, exactly as :class:`eapopt.loop.simulation.PlantRecursion`
does, and runs the closed loop through ``<prefix>_step_feedthrough``; its output
(y, u, usat per sample, ``%.17g``) is compared with :func:`eapopt.loop.simulation.simulate`.
In double precision the arithmetic is the same operation for operation, so the
check is to 1e-9 (in practice the difference is 0).  The float build is checked
against the same double simulation with the tolerances derived at ``FLOAT_MARGIN``.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from c_compiler import CC, NO_CC, REQUIRE_CC, compile_c, need_cc, run_c

import eapopt as ea
from eapopt.cli import main
from eapopt.errors import DesignError, EapoptError
from eapopt.loop.pid import PID, ControllerState, law_coefficients, load_design, pid_step, save_design
from eapopt.loop.simulation import plant_recursion, simulate
from eapopt.report.c_export import CCode, c_literal, export_c

PAPER = dict(Kp=0.648939862745625, Ki=11.688168627187508, Kd=2.6620274508749972e-05, Ka=50.0, Ts=0.004)
TS = PAPER["Ts"]

DESIGNS = {
    "paper": PID(**PAPER, u_min=-7, u_max=7, method="paper"),
    "paper-3V": PID(**PAPER, u_min=-3, u_max=3, method="paper"),
    "none": PID(**PAPER, u_min=-7, u_max=7, antiwindup="none"),
    "clamping": PID(**PAPER, u_min=-7, u_max=7, antiwindup="clamping"),
    "clamping-3V": PID(**PAPER, u_min=-3, u_max=3, antiwindup="clamping"),
    "filtered": PID(**PAPER, u_min=-7, u_max=7, Tf=0.01, b=0.8, c=0.5),
    "unsaturated": PID(**PAPER),
    "one-sided": PID(**PAPER, u_min=-2.0, antiwindup="clamping"),
}


def _step(size, seconds=20.0):
    return np.full(int(round(seconds / TS)), float(size))


def _back_and_forth():
    """0 until 5 s, then +0.8 / -0.8 alternating every 10 s, 55 s in all."""
    t = np.arange(int(round(55.0 / TS))) * TS
    r = np.zeros_like(t)
    on = t >= 5.0 - 1e-9
    r[on] = np.where(np.floor((t[on] - 5.0 + 1e-9) / 10.0) % 2 == 0, 0.8, -0.8)
    return r


REFS = {"step-0.8mm": lambda: _step(0.8), "step-50um": lambda: _step(0.05), "back-and-forth": _back_and_forth}

#: (design, reference) pairs of the paper's scenarios and of each law option.
CASES = [
    ("paper", "step-0.8mm"),
    ("paper", "step-50um"),
    ("paper-3V", "back-and-forth"),
    ("none", "step-0.8mm"),
    ("clamping", "step-0.8mm"),
    ("clamping-3V", "back-and-forth"),
    ("filtered", "step-0.8mm"),
    ("filtered", "back-and-forth"),
    ("unsaturated", "step-0.8mm"),
    ("one-sided", "back-and-forth"),
]

#: Float tolerance (closed loop).  A float integrator I stops moving once its
#: increment Ki*Ts*e is below half an ulp of I: the single-precision loop can rest
#: anywhere in a dead band |e| < ulp32(I)/(2*Ki*Ts) where the double loop converges
#: to e = 0 (for I = 6.2 V: ulp = 4.8e-7 V, band 5.1e-6 mm; 50 um step: 3.2e-7 mm).
#: So y may differ by that band and u by the band over the plant's DC gain.  The
#: tolerance is FLOAT_MARGIN bands, a fixed property of float32 and the gains, not
#: a number fitted to the run.  The clamping law is discontinuous (the integrator
#: stops or not on the sign of a comparison), so a decision can flip at a sample
#: where the two precisions straddle a limit; its y is held to 1e-4 of the step and
#: usat to 1e-3 of the drive scale, and u beyond the limit is not compared.
FLOAT_MARGIN = 4.0
#: Float tolerance (open loop, ``_step`` fed a measured sequence): no feedback
#: corrects the integrator's rounding, which random-walks ~sqrt(N) ulps (6000
#: samples, ulp(8 V) = 9.5e-7 V: ~7e-5 V, 1e-5 of the scale).
FLOAT_TOL_OPEN = 1e-4


def _deadband(sim, pid: PID) -> float:
    """ulp32 of the largest integrator value over 2*Ki*Ts (mm)."""
    big = max(float(np.max(np.abs(sim.integrator))), float(np.max(np.abs(sim.usat))), 1e-3)
    return float(np.spacing(np.float32(big))) / (2.0 * pid.Ki * pid.Ts)


if CC is None and not REQUIRE_CC:
    import warnings

    warnings.warn(NO_CC, pytest.PytestWarning, stacklevel=1)  # in the warnings summary of every run


def _harness(prefix: str) -> str:
    """C main(): the plant of eq. (3) + the exported controller, three modes.

    ``c`` closed loop through ``_step_feedthrough`` (reads r, prints y u usat);
    ``o`` open loop through ``_step`` (reads r ym, prints usat);
    ``d`` closed loop through ``_step`` with one sample of delay (prints y usat).
    """
    plant = plant_recursion(ea.paper_model())
    nz = plant.order
    lit = lambda v: "%.17g" % v  # noqa: E731
    R = f"{prefix}_real"
    return f"""#include <stdio.h>
#include "{prefix}.h"

#define NZ {nz}
static const double NUM[NZ + 1] = {{{", ".join(lit(v) for v in plant.num)}}};
static const double DEN[NZ + 1] = {{{", ".join(lit(v) for v in plant.den)}}};

static void plant_next(double *z, double u, double y)
{{
    int i;
    for (i = 0; i < NZ; i++)
        z[i] = NUM[i + 1] * u - DEN[i + 1] * y + (i + 1 < NZ ? z[i + 1] : 0.0);
}}

int main(int argc, char **argv)
{{
    {prefix}_state s;
    double z[NZ], r, ymd, y, ua = 0.0;
    {R} u, ym, usat;
    int i;
    char mode = argc > 1 ? argv[1][0] : 'c';
    {prefix}_init(&s);
    for (i = 0; i < NZ; i++) z[i] = 0.0;
    if (mode == 'c') {{
        while (scanf("%lf", &r) == 1) {{
            usat = {prefix}_step_feedthrough(&s, ({R})r, ({R})z[0], ({R})NUM[0], &u, &ym);
            y = z[0] + NUM[0] * (double)usat;
            plant_next(z, (double)usat, y);
            printf("%.17g %.17g %.17g\\n", y, (double)u, (double)usat);
        }}
    }} else if (mode == 'o') {{
        while (scanf("%lf %lf", &r, &ymd) == 2)
            printf("%.17g\\n", (double){prefix}_step(&s, ({R})r, ({R})ymd));
    }} else if (mode == 'd') {{
        while (scanf("%lf", &r) == 1) {{
            y = z[0] + NUM[0] * ua;
            usat = {prefix}_step(&s, ({R})r, ({R})y);
            plant_next(z, ua, y);
            ua = (double)usat;
            printf("%.17g %.17g\\n", y, ua);
        }}
    }} else {{
        return 2;
    }}
    return 0;
}}
"""


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """``build(design_key, precision) -> path of the compiled harness`` (cached)."""
    need_cc()
    root = tmp_path_factory.mktemp("cexport")
    cache: dict = {}

    def _build(key: str, precision: str = "double", prefix: str = "eapopt_pid") -> Path:
        if (key, precision, prefix) in cache:
            return cache[key, precision, prefix]
        d = root / f"{key}-{precision}-{prefix}"
        code = export_c(DESIGNS[key], precision=precision, prefix=prefix)
        code.write(d)
        (d / "harness.c").write_text(_harness(prefix))
        exe = compile_c(d / "harness", [d / f"{prefix}.c", d / "harness.c"])
        cache[key, precision, prefix] = exe
        return exe

    return _build


def _run(exe: Path, mode: str, rows) -> np.ndarray:
    out = run_c(exe, [mode], rows)
    assert out.shape[0] == len(rows)
    return out


def _scale_u(sim) -> float:
    return max(1.0, float(np.max(np.abs(sim.usat))))


# ----------------------------------------------------------- closed loop, b0 != 0
@pytest.mark.parametrize("key,ref", CASES)
def test_double_matches_simulate_sample_for_sample(build, key, ref):
    r = REFS[ref]()
    sim = simulate(ea.paper_model(), DESIGNS[key], r)
    out = _run(build(key, "double"), "c", r)
    for j, name in enumerate(("y", "u", "usat")):
        dev = np.max(np.abs(out[:, j] - getattr(sim, name)))
        assert dev <= 1e-9, f"{key}/{ref}: max |{name}_C - {name}_py| = {dev:.3g}"
    if DESIGNS[key].saturates and ref != "step-50um":
        assert sim.saturated  # the saturation / anti-windup branch was exercised


@pytest.mark.parametrize("key,ref", CASES)
def test_float_matches_simulate_within_single_precision(build, key, ref):
    pid = DESIGNS[key]
    r = REFS[ref]()
    model = ea.paper_model()
    sim = simulate(model, pid, r)
    out = _run(build(key, "float"), "c", r)
    size = float(np.max(np.abs(r)))
    dy = np.max(np.abs(out[:, 0] - sim.y))
    du = np.max(np.abs(out[:, 1] - sim.u))
    dusat = np.max(np.abs(out[:, 2] - sim.usat))
    tol_y = FLOAT_MARGIN * _deadband(sim, pid)
    tol_u = tol_y / abs(model.dc_gain())
    if pid.antiwindup == "clamping":
        tol_y = max(tol_y, 1e-4 * size)
        tol_u = max(tol_u, 1e-3 * _scale_u(sim))
        du = 0.0
    assert dy <= tol_y, f"{key}/{ref}: float y deviation {dy:.3g} mm > {tol_y:.3g}"
    assert max(du, dusat) <= tol_u, f"{key}/{ref}: float u deviation {max(du, dusat):.3g} V > {tol_u:.3g}"
    assert dy <= 1e-4 * size  # the brief's bound, whatever the law
    lim = max(abs(pid.u_min), abs(pid.u_max))
    assert np.all(np.abs(out[:, 2]) <= lim)  # float limits are exact (-7.0f, 3.0f, 2.0f)


# ------------------------------------------------------ the board form, b0 = 0
def _pid_step_sequence(pid: PID, r, ym) -> np.ndarray:
    co = law_coefficients(pid)
    st = ControllerState(0.0, 0.0, 0.0)
    out = np.empty(len(r))
    for k, (rk, yk) in enumerate(zip(r.tolist(), ym.tolist())):
        _, usat, _, st = pid_step(co, st, rk, yk, 0.0, pid.u_min, pid.u_max, pid.antiwindup)
        out[k] = usat
    return out


@pytest.mark.parametrize("key", ["paper", "none", "clamping", "filtered", "one-sided", "unsaturated"])
def test_step_equals_pid_step_on_a_measured_sequence(build, key):
    pid = DESIGNS[key]
    r = _back_and_forth()[:6000]
    ym = simulate(ea.paper_model(), pid, r).ym + np.random.default_rng(7).normal(0.0, 0.01, r.size)
    ref = _pid_step_sequence(pid, r, ym)
    got = _run(build(key, "double"), "o", np.c_[r, ym])[:, 0]
    assert np.max(np.abs(got - ref)) <= 1e-9
    got32 = _run(build(key, "float"), "o", np.c_[r, ym])[:, 0]
    assert np.max(np.abs(got32 - ref)) / max(1.0, np.max(np.abs(ref))) <= FLOAT_TOL_OPEN


def test_step_in_a_one_sample_delay_loop_equals_simulate_delay(build):
    # a board that writes the DAC one tick late: simulate(delay_samples=1); eq. (4)'s
    # z = -1 derivative pole makes that loop unstable, the filtered law is not
    pid = DESIGNS["filtered"]
    r = _step(0.8)
    sim = simulate(ea.paper_model(), pid, r, delay_samples=1)
    out = _run(build("filtered", "double"), "d", r)
    assert np.max(np.abs(out[:, 0] - sim.y)) <= 1e-9
    assert np.max(np.abs(out[:, 1] - sim.usat)) <= 1e-9


def test_custom_prefix_compiles_and_runs(build):
    r = _step(0.8, 2.0)
    out = _run(build("paper", "float", prefix="eap_x1"), "c", r)
    sim = simulate(ea.paper_model(), DESIGNS["paper"], r)
    assert np.max(np.abs(out[:, 0] - sim.y)) / 0.8 <= 1e-4


# ------------------------------------------------------------ generated text
def test_generated_code_is_dependency_free_and_deterministic():
    a = export_c(DESIGNS["paper"], units=("V", "mm"))
    b = export_c(DESIGNS["paper"], units=("V", "mm"))
    assert a == b
    assert isinstance(a, CCode) and a.header_name == "eapopt_pid.h" and a.source_name == "eapopt_pid.c"
    for text in (a.header, a.source):
        assert "generated by eapopt" in text.lower()
        assert "#include <" not in text and "math.h" not in text and "HUGE_VAL" not in text
    assert '#include "eapopt_pid.h"' in a.source
    assert "Kp = 0.648939862745625 V/mm" in a.header
    assert "Ka = 50.0" in a.header and "[-7.0, 7.0] V" in a.header and "back-calculation" in a.header
    assert "typedef double eapopt_pid_real;" in a.header
    assert "eapopt_pid_real eapopt_pid_step(eapopt_pid_state *s, eapopt_pid_real r, eapopt_pid_real ym);" in a.header
    assert "_step_feedthrough(" in a.header


def test_float_code_has_only_float_literals():
    code = export_c(DESIGNS["filtered"], precision="float")
    assert "typedef float eapopt_pid_real;" in code.header
    code_only = re.sub(r"/\*.*?\*/", "", code.header + code.source, flags=re.S)
    lits = re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?|\d+e[-+]?\d+)(f?)(?![\w.])", code_only)
    assert lits and all(suffix == "f" for _, suffix in lits), lits


def test_infinite_limits_are_flags_not_values():
    h = export_c(DESIGNS["unsaturated"]).header
    assert "#define EAPOPT_PID_HAS_U_MIN 0" in h and "#define EAPOPT_PID_HAS_U_MAX 0" in h
    assert "EAPOPT_PID_SATURATES 0" in h and "EAPOPT_PID_U_MIN" not in h.replace("HAS_U_MIN", "")
    h = export_c(DESIGNS["one-sided"]).header
    assert "#define EAPOPT_PID_HAS_U_MIN 1" in h and "#define EAPOPT_PID_HAS_U_MAX 0" in h
    assert "#define EAPOPT_PID_U_MIN (-2.0)" in h


def test_literals_round_trip():
    rng = np.random.default_rng(0)
    xs = np.r_[rng.standard_normal(200) * 10.0 ** rng.integers(-8, 4, 200), 0.0, 1.0, -7.0, 0.004, 50.0]
    for x in xs:
        s = c_literal(x)
        assert float(s) == x
        s32 = c_literal(x, "float")
        assert s32.endswith("f") and np.float32(s32[:-1]) == np.float32(x)
    assert c_literal(7.0) == "7.0" and c_literal(7.0, "float") == "7.0f"
    with pytest.raises(DesignError):
        c_literal(math.inf)


@pytest.mark.parametrize("kw", [dict(precision="half"), dict(prefix="9lives"), dict(prefix="my-pid"),
                                dict(prefix="int"), dict(prefix="")])
def test_bad_options_raise_design_error(kw):
    with pytest.raises(DesignError):
        export_c(DESIGNS["paper"], **kw)


def test_write_is_all_or_nothing(tmp_path):
    code = export_c(DESIGNS["paper"])
    (tmp_path / "eapopt_pid.c").mkdir()  # a folder where the source file should go
    with pytest.raises(EapoptError):
        code.write(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eapopt_pid.c"]
    assert not any((tmp_path / "eapopt_pid.c").iterdir())


# --------------------------------------------------------------------- CLI
@pytest.fixture
def design_file(tmp_path):
    p = tmp_path / "design.json"
    save_design(DESIGNS["paper"], p, margins={"phase_margin_deg": 57.4})
    return p


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_cli_export_writes_header_and_source(tmp_path, design_file, capsys):
    out = tmp_path / "dsp"
    assert main(["export", str(design_file), "--c", "--out", str(out)]) == 0
    code = export_c(load_design(design_file))
    assert (out / "eapopt_pid.h").read_text() == code.header
    assert (out / "eapopt_pid.c").read_text() == code.source
    msg = capsys.readouterr().out
    assert "eapopt_pid.h" in msg and "double precision" in msg


def test_cli_float_prefix_and_default_folder(tmp_path, design_file, monkeypatch, capsys):
    work = tmp_path / "here"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["export", str(design_file), "--c", "--float", "--prefix", "eap_ctrl"]) == 0
    assert _listing(work) == ["eap_ctrl.c", "eap_ctrl.h"]
    assert "typedef float eap_ctrl_real;" in (work / "eap_ctrl.h").read_text()
    assert "float precision" in capsys.readouterr().out


def _bad(tmp_path, argv, capsys, needle):
    before = _listing(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("eapopt: error: ") and err.count("\n") == 1 and needle in err, err
    assert _listing(tmp_path) == before  # nothing written, no folder created


def test_cli_missing_file(tmp_path, capsys):
    _bad(tmp_path, ["export", str(tmp_path / "nope.json"), "--c", "--out", str(tmp_path / "o")], capsys,
         "no such design file")


def test_cli_not_a_design(tmp_path, capsys):
    p = tmp_path / "model.json"
    p.write_text(json.dumps({"kind": "eapopt.model", "A": [1, -0.5]}))
    _bad(tmp_path, ["export", str(p), "--c", "--out", str(tmp_path / "o")], capsys, "not an eapopt design")
    q = tmp_path / "broken.json"
    q.write_text("{ not json")
    _bad(tmp_path, ["export", str(q), "--c", "--out", str(tmp_path / "o")], capsys, "not valid JSON")
    d = tmp_path / "unknown.json"
    d.write_text(json.dumps({**DESIGNS["paper"].to_dict(), "Kq": 1.0}))
    _bad(tmp_path, ["export", str(d), "--c", "--out", str(tmp_path / "o")], capsys, "unknown field")


def test_cli_unwritable_folder(tmp_path, design_file, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    _bad(tmp_path, ["export", str(design_file), "--c", "--out", str(blocker / "sub")], capsys, "output folder")
    _bad(tmp_path, ["export", str(design_file), "--c", "--out", str(blocker)], capsys, "output folder")


def test_cli_bad_prefix_and_no_format(tmp_path, design_file, capsys):
    _bad(tmp_path, ["export", str(design_file), "--c", "--prefix", "1x", "--out", str(tmp_path / "o")], capsys,
         "not a C identifier")
    _bad(tmp_path, ["export", str(design_file), "--out", str(tmp_path / "o")], capsys, "--c")
