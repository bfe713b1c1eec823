"""The tuner without a browser: what the page shows is the library's, and the command's errors.

Also the notebooks' rich output (``_repr_html_``) of the results people print.  The browser
itself is driven in ``tests/test_app_browser.py``.
"""

from __future__ import annotations

import json
import math
import re
from html import escape as html_escape

import numpy as np
import pytest

import eapopt as ea
from eapopt._util.formatting import fmt
from eapopt.cli import main

HAND = ea.PID(Kp=0.65, Ki=11.7, Kd=3e-5, Ka=50, Ts=0.004, u_min=-7, u_max=7)
QUICK = {"n_sobol": 16, "n_random": 0}


@pytest.fixture(scope="module")
def curve():
    from eapopt.app.session import build_curve, load_inputs

    return build_curve(load_inputs("paper"), "ms=0.9,1.4", tune_options=QUICK)


@pytest.mark.slow  # the curve: two tunings
def test_a_point_view_is_the_point_verified_compared_and_exported(curve, tmp_path):
    from eapopt.app.session import point_view
    from eapopt.loop.pid import design_from_dict

    i = curve.verified[-1]
    pt = curve.result.points[i]
    view = point_view(curve, i)
    design = design_from_dict(pt.design_file)
    row = ea.compare([design], problem=curve.problem).rows[0]
    shown = dict(view.numbers())
    assert shown["Ms"] == fmt(row["ms"]) and shown["GM"] == f"{fmt(row['gain_margin_db'])} dB"
    assert shown["settling 2% (step-0.8mm)"] == f"{fmt(row['settling_time_s'])} s"
    assert shown["PM"].startswith(fmt(row["phase_margin_deg"]))
    assert math.isclose(row["settling_time_s"], pt.objective_value, rel_tol=1e-9)  # the curve's own number
    assert view.verified and all(ok for ok, _ in view.status_lines())
    assert any(t.startswith("Ms: ") and "needs <= 1.4" in t for _, t in view.status_lines())
    rec = json.loads(view.design_json())
    assert rec["kind"] == "eapopt.design" and rec["Kp"] == design.Kp and rec["tradeoff"] == {"ms_max": 1.4}
    path = tmp_path / "d.json"
    path.write_text(view.design_json())
    assert main(["export", str(path), "--c", "--out", str(tmp_path)]) == 0
    assert view.c_code().source == (tmp_path / "eapopt_pid.c").read_text()
    f, loops = view.f_hz, view.loop  # the loop drawn is L = C P at those frequencies
    num, den = design.tf_num_den()
    z = np.exp(2j * np.pi * f[[0, -1]] * design.Ts)
    want = np.polyval(num, z) / np.polyval(den, z) * curve.problem.model.frequency_response(f[[0, -1]])
    np.testing.assert_allclose(loops[[0, -1]], want, rtol=1e-12)


@pytest.mark.slow  # the curve: two tunings
def test_a_tighter_limit_the_design_breaks_is_reported_failing(curve):
    """The paper's design (Ms 1.26) checked under Ms <= 0.9: the view says it fails, and why."""
    from eapopt.app.session import design_view

    view = design_view(curve, curve.reference_design, 0.9, "paper design", curve.reference_design.to_dict())
    assert not view.verified
    bad = [t for ok, t in view.status_lines() if not ok]
    assert bad and bad[0].startswith("Ms: 1.26") and "needs <= 0.9" in bad[0]
    assert dict(view.numbers())["settling 2% (step-0.8mm)"] == "4.616 s"


@pytest.mark.slow  # the curve: two tunings
def test_the_tune_button_is_tune_with_the_limit(curve):
    from eapopt.app.session import tuned_view

    lines = []
    res, view = tuned_view(curve, 1.4, progress=lines.append, tune_options=QUICK)
    ref = ea.tune(curve.problem, constraints={"ms_max": 1.4}, **QUICK)
    assert res.design.to_dict() == ref.design.to_dict() and res.objective_value == ref.objective_value
    assert lines, "no progress line reached the page"
    assert view.record == res.design_record()
    assert dict(view.numbers())["Ms"] == fmt(ref.margins[0].ms)


def test_load_inputs_replaces_the_plant_and_keeps_the_cli_errors(tmp_path, capsys):
    from eapopt.app.session import load_inputs

    p = load_inputs("paper", "paper-eq2")
    from eapopt.models.polynomial import load_model_or_name

    assert p.model.to_dict() == load_model_or_name("paper-eq2").to_dict() != ea.paper_model().to_dict()
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ea.EapoptError) as exc:
        load_inputs("paper", str(bad))
    assert main(["tune", "--model", str(bad)]) == 2
    assert capsys.readouterr().err.strip() == f"eapopt: error: {exc.value}"
    with pytest.raises(ea.ProblemError) as exc:
        load_inputs(str(tmp_path / "none.toml"))
    assert main(["tune", "--problem", str(tmp_path / "none.toml")]) == 2
    assert capsys.readouterr().err.strip() == f"eapopt: error: {exc.value}"


def test_eapopt_app_without_panel_says_what_to_install(monkeypatch, capsys):
    import eapopt.app.server as server

    monkeypatch.setattr(server, "app_available", lambda: False)
    assert main(["app", "--no-browser"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "eapopt: error: eapopt app needs HoloViz Panel: pip install 'eapopt[app]'"


def test_eapopt_app_refuses_a_bad_problem_before_serving(tmp_path, capsys, monkeypatch):
    import eapopt.app.server as server

    monkeypatch.setattr(server, "app_available", lambda: True)  # the problem is read before panel is imported
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [\n")
    assert main(["app", "--no-browser", "--problem", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"eapopt: error: {bad}: invalid TOML")


def _cells(html: str) -> list[str]:
    return re.findall(r"<td>(.*?)</td>", html)


def test_comparison_html_has_every_row_of_the_text_table():
    cmp = ea.compare([HAND], problem=ea.load_problem("paper"))
    html = cmp._repr_html_()
    cells = _cells(html)
    for r in cmp.rows:
        assert fmt(r["settling_time_s"]) in cells and fmt(r["overshoot_pct"]) in cells
    assert html.count("<tr>") == len(cmp.rows) + 1


@pytest.mark.slow  # the curve: two tunings
def test_tune_and_tradeoff_html(curve):
    res = ea.tune(curve.problem, constraints={"ms_max": 1.4}, **QUICK)
    html = res._repr_html_()
    assert res.summary_line() in html.replace("&#x27;", "'")
    assert fmt(res.margins[0].phase_margin_deg) in _cells(html)
    assert html.count("FAILS") == sum(not c["ok"] for c in res.checks)
    th = curve.result._repr_html_()
    assert "data:image/png;base64," in th
    assert [fmt(p.objective_value) for p in curve.result.points] == [
        c for c in _cells(th) if c in {fmt(p.objective_value) for p in curve.result.points}][:len(curve.result.points)]


def test_fit_html():
    data = ea.load_data(ea.default_data_path())
    fit = ea.fit(data, structure="arx", orders=(2, 2, 0))
    html = fit._repr_html_()
    cells = _cells(html)
    for name, v in zip(fit.parameter_names, fit.theta):
        assert name in cells and fmt(float(v)) in cells
    assert html_escape(fit.verdict) in html and fit.verdict.startswith("ok (") == fit.ok
