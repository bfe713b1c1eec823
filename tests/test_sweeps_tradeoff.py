"""Trade-off curves: the vary parser, equal results on every backend, refusals, resume, the CLI."""

from __future__ import annotations

import json
import math

import pytest

import eapopt as ea
from eapopt._util.executor import SerialExecutor, make_executor
from eapopt.cli import main
from eapopt.errors import SweepError
from eapopt.sweeps import parse_vary, tradeoff
from eapopt.sweeps.store import TaskStore

FAST = {"n_sobol": 16, "n_random": 0}  # a small multi-start: each point a full verified tune, in about 1 s


@pytest.fixture(scope="module")
def robust():
    return ea.load_problem(ea.default_problem_path("paper-robust"))


@pytest.fixture(scope="module")
def serial(robust):
    return tradeoff(robust, "ms=0.9,1.2,1.6", tune_options=FAST, with_limit=False)


def test_parse_vary_ranges_and_names(robust):
    v = parse_vary("ms=1.2:2.0:9", robust)
    assert v.key == "ms_max" and v.check == "ms" and v.label == "Ms"
    assert v.values == pytest.approx([1.2 + 0.1 * i for i in range(9)], abs=1e-12)
    assert parse_vary("delay-margin=0:3:4", robust).values == (0.0, 1.0, 2.0, 3.0)
    d = parse_vary("noise-gain=24,16,8", robust)  # strictly decreasing is monotone too
    assert (d.key, d.values, d.unit) == ("noise_gain_max", (24.0, 16.0, 8.0), "V/mm")
    assert parse_vary(("pm_deg", [40, 50]), robust).key == "pm_deg"
    assert parse_vary("ms_max=1.5:1.5:1", robust).values == (1.5,)


@pytest.mark.parametrize("text, msg", [
    ("ms=1.2:2.0:0", "the range is empty"),
    ("ms=", "the range is empty"),
    ("ms=1.2,1.6,1.4", "not strictly monotone"),
    ("ms=1.2:1.2:3", "not strictly monotone"),
    ("ms=1.2:2.0", "give LO:HI:N"),
    ("ms=1.2:2.0:x", "must be a whole number"),
    ("ms=1.2:2.0:1", "one point needs LO = HI"),
    ("ms=a,b", "give LO:HI:N"),
    ("ms=-1,2", "non-negative"),
    ("ms=1,inf", "finite"),
    ("delay-margin=0:1:3", "whole number of samples"),
    ("speed=1:2:3", "not a constraint that can be varied; use one of ms, mt, pm, gm, delay-margin, drive-noise"),
    ("ms 1.2", "give NAME=LO:HI:N"),
])
def test_parse_vary_rejects(robust, text, msg):
    with pytest.raises(SweepError, match=msg):
        parse_vary(text, robust)


@pytest.mark.slow  # 4-5 s of CPU (three verified tunes): CI runs it with -m slow
def test_points_refusals_and_reached_values(serial):
    p09, p12, p16 = serial.points
    assert not p09.verified and p09.status == "refused" and "Ms" in p09.refusal and p09.design_file is None
    assert math.isinf(p09.objective_value)
    for p in (p12, p16):
        assert p.verified and p.design_file["verified"] is True
        assert p.achieved <= p.value + 1e-6 and p.achieved == pytest.approx(p.ms)  # the Ms reached, verified
        assert p.design_file["constraints"]["ms_max"] == p.value
    assert p16.objective_value <= p12.objective_value  # a looser limit, here not slower
    assert serial.failures == (p09,) and serial.best() is (p16 if p16.objective_value < p12.objective_value else p12)
    assert serial.point_at(1.25) is p12
    d = serial.to_dict()
    assert [q["status"] for q in d["points"]] == ["refused", "verified", "verified"]
    assert "refused" in serial.table() and "1 without a design" in serial.summary()


def _same(a, b):
    from eapopt._util.files import json_safe  # nan -> "nan": equal to itself

    def key(r):
        return json_safe([(p.value, p.status, p.objective_value, p.achieved, p.refusal, dict(p.gains))
                          for p in r.points])

    return key(a) == key(b)


@pytest.mark.slow  # spawns two processes (tests/test_executor.py covers the backend in the default run)
def test_local_processes_equal_serial(robust, serial):
    with make_executor(2) as ex:
        par = tradeoff(robust, "ms=0.9,1.2,1.6", tune_options=FAST, with_limit=False, executor=ex)
    assert _same(par, serial) and par.backend == "2 local processes"


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_dask_cluster_equals_serial(robust, serial, dask_scheduler):
    with make_executor(scheduler=dask_scheduler) as ex:
        res = tradeoff(robust, "ms=0.9,1.2,1.6", tune_options=FAST, with_limit=False, executor=ex)
    assert _same(res, serial) and res.backend.startswith("dask cluster at tcp://127.0.0.1:")


def test_a_crashing_task_is_reported_not_raised(robust, monkeypatch):
    def crash(*_a, **_k):
        raise ZeroDivisionError("no_such_luck")

    monkeypatch.setattr("eapopt.tuning.tune", crash)
    res = tradeoff(robust, "ms=1.2,1.6", with_limit=False)
    assert [p.status for p in res.points] == ["error", "error"]
    assert all(p.error.startswith("ZeroDivisionError: ") and "no_such_luck" in p.error for p in res.points)


def test_unknown_and_bad_tune_options_are_refused_before_any_task(robust):
    from eapopt.errors import TuningError

    with pytest.raises(TuningError, match="unknown tune option.*no_such_option"):
        tradeoff(robust, "ms=1.2,1.6", tune_options={"no_such_option": 1}, with_limit=False)
    with pytest.raises(TuningError, match="n_sobol must be a whole number"):
        tradeoff(robust, "ms=1.2,1.6", tune_options={"n_sobol": -1}, with_limit=False)
    with pytest.raises(TuningError, match="search must be a SearchOptions"):
        tradeoff(robust, "ms=1.2,1.6", tune_options={"search": 3}, with_limit=False)


@pytest.mark.slow
def test_resume_reuses_matching_points_only(robust, serial, tmp_path):
    store = TaskStore(tmp_path / "points")
    first = tradeoff(robust, "ms=0.9,1.2,1.6", tune_options=FAST, with_limit=False, store=store)
    assert first.resumed == 0 and len(list((tmp_path / "points").glob("*.json"))) == 3
    again = tradeoff(robust, "ms=0.9,1.2,1.6", tune_options=FAST, with_limit=False,
                     store=TaskStore(tmp_path / "points", resume=True), executor=SerialExecutor())
    assert again.resumed == 3 and _same(again, serial)
    # another seed is another computation: nothing reused
    other = tradeoff(robust, "ms=1.6", tune_options=FAST, with_limit=False, seed=1,
                     store=TaskStore(tmp_path / "points", resume=True))
    assert other.resumed == 0


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_physical_limit_is_the_floor(robust):
    res = tradeoff(robust, "delay-margin=0:1:2", tune_options=FAST)
    assert res.physical_limit_s == pytest.approx(1.552)  # the LP of eq. (3) at +-7 V, 2 % band
    assert all(p.objective_value >= res.physical_limit_s for p in res.points)
    assert res.points[0].achieved == 0.0 and res.points[1].achieved >= 1  # whole samples of delay tolerated


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_cli_writes_table_figure_and_design(tmp_path, capsys):
    out, design = tmp_path / "to", tmp_path / "d.json"
    rc = main(["tradeoff", "--problem", str(ea.default_problem_path("paper-robust")), "--vary", "ms=1.2,1.6",
               "--sobol", "16", "--random", "0", "--workers", "1", "--no-limit", "--out", str(out),
               "--out-design", str(design), "--at", "1.2"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "paper design (pole cancellation" in cap.out  # the plant is the paper's: its design is marked
    for f in ("tradeoff.csv", "tradeoff.md", "tradeoff.json", "tradeoff.png"):
        assert (out / f).stat().st_size > 100
    d = json.loads(design.read_text())
    assert d["kind"] == "eapopt.design" and d["tradeoff"] == {"ms_max": 1.2} and d["margins"]["ms"] <= 1.2
    j = json.loads((out / "tradeoff.json").read_text())
    from eapopt.loop.stability_margins import margins
    from eapopt.study import paper_design

    paper_ms = margins(ea.paper_model(), paper_design().pid).ms  # marked at its own Ms
    assert j["marks"][0]["label"].startswith("paper design") and j["marks"][0]["x"] == pytest.approx(paper_ms)
    assert (out / "tradeoff.csv").read_text().splitlines()[0].startswith("ms_max,status,settling (s)")


@pytest.mark.parametrize("extra, msg", [
    (["--vary", "ms=1.2:2.0:0"], "the range is empty"),
    (["--vary", "ms=1.6,1.2,1.4"], "not strictly monotone"),
    (["--vary", "ms=1.2,1.6", "--workers", "0"], "--workers must be a whole number >= 1, got 0"),
    (["--vary", "ms=1.2,1.6", "--resume"], "--resume needs --out DIR"),
    (["--vary", "ms=1.2,1.6", "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1"],
     "no dask scheduler answers at tcp://127.0.0.1:9"),
])
def test_cli_bad_input_is_one_line_exit_2(capsys, extra, msg):
    if "--scheduler" in extra:
        pytest.importorskip("distributed")
    assert main(["tradeoff"] + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eapopt: error: ") and msg in err[0]


@pytest.mark.slow
def test_a_point_a_tighter_limit_beats_is_retuned_from_that_design(robust):
    """The curve is monotone: a looser limit never reads worse than a tighter one, because a
    point that a tighter point beats is tuned again from the tighter point's design."""
    first = tradeoff(robust, "noise-gain=22,8", with_limit=False)
    loose, tight = first.points
    assert loose.verified and tight.verified
    assert loose.objective_value <= tight.objective_value * (1 + 1e-12)
    assert first.dominated() == {}
    if loose.warm_start is not None:  # the first tuning at 22 stopped above the one at 8
        assert loose.warm_start == 8.0 and "re-tuned from the design at 8" in first.table()


@pytest.mark.slow  # over 3 s on 2 cores: CI runs it with -m slow
def test_vary_drive_noise_is_the_rms_drive_from_sensor_noise(robust):
    """``--vary drive-noise`` varies ``drive_noise_rms`` (input unit): it needs a sensor-noise
    level; each verified point's drive noise (noise_std ||KS||_2 of its design) is within its
    limit, and the tighter limit binds (a slower design than the looser one's)."""
    import dataclasses

    from eapopt.loop.noise import noise_h2_of
    from eapopt.loop.pid import PID

    with pytest.raises(SweepError, match="the drive noise needs the sensor noise"):
        parse_vary("drive-noise=0.1,0.04", robust)  # the paper's model carries no noise level
    noisy = dataclasses.replace(robust, plant=dataclasses.replace(robust.plant, noise_std=0.05))
    v = parse_vary("drive-noise=0.1,0.04", noisy)
    assert (v.key, v.check, v.unit) == ("drive_noise_rms", "drive_noise_rms", "V")
    assert parse_vary("noise-gain=24,8", robust).key == "noise_gain_max"
    res = tradeoff(noisy, v, tune_options=FAST, with_limit=False)
    loose, tight = res.points
    assert loose.verified and tight.verified
    for p in res.points:
        d = PID(**{k: p.gains[k] for k in ("Kp", "Ki", "Kd", "Ka")}, Ts=noisy.controller.Ts)
        assert p.achieved == pytest.approx(0.05 * noise_h2_of(noisy.model, d), rel=1e-9)
        assert p.achieved <= p.value * (1 + 1e-6)
    assert tight.achieved < loose.value * 0.5 and tight.objective_value > loose.objective_value
