"""Input/output records and their files (eapopt.data.iodata)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from eapopt.cli import main
from eapopt.data.iodata import ExperimentSet, IOData, check_identification_data, load_data, merge_experiments, save_data
from eapopt.errors import DataError, EapoptError

TS = 0.004


def record(n=200, Ts=TS, name="rec", seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * Ts
    return IOData(t=t, u=rng.normal(size=n), y=rng.normal(size=n), name=name)


def data_error(call) -> str:
    with pytest.raises(DataError) as ei:
        call()
    msg = str(ei.value)
    assert isinstance(ei.value, EapoptError) and msg and "\n" not in msg
    return msg


# ---------------------------------------------------------------- basics
def test_iodata_is_frozen_and_readonly():
    d = record()
    assert d.n == len(d) == 200 and d.Ts == pytest.approx(TS) and d.duration == pytest.approx(0.8)
    assert d.units == ("s", "", "")  # no unit is assumed
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.name = "x"  # type: ignore[misc]
    with pytest.raises(ValueError):
        d.u[0] = 1.0
    src = np.zeros(5)
    e = IOData(t=np.arange(5) * 0.1, u=src, y=src)
    src[0] = 9.0  # the record took a copy
    assert e.u[0] == 0.0


# ------------------------------------------------------------ round trips
@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat", ".txt"])
def test_round_trip(tmp_path, suffix):
    d = record()
    p = save_data(d, tmp_path / f"d{suffix}", header_comment="made by a test\nsecond line")
    back = load_data(p)
    assert back.name == "d" and back.n == d.n and back.Ts == pytest.approx(d.Ts, rel=1e-12)
    tol = 1e-9 if suffix in (".csv", ".txt") else 0.0
    np.testing.assert_allclose(back.t, d.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.u, d.u, rtol=tol, atol=tol)
    np.testing.assert_allclose(back.y, d.y, rtol=tol, atol=tol)
    if suffix == ".csv":
        assert p.read_text().startswith("# made by a test\n# second line\nt,u,y\n")


@pytest.mark.parametrize("Ts", [1 / 300, 0.001, 1e-4, 0.0123456789])
def test_csv_round_trip_keeps_the_time_uniform(tmp_path, Ts):
    t = 2.5 + np.arange(1000) * Ts  # an offset start as well
    d = IOData(t=t, u=np.sin(t), y=np.cos(t))
    back = load_data(save_data(d, tmp_path / "d.csv"))
    assert back.Ts == pytest.approx(Ts, rel=1e-9)


def test_selectable_column_names_and_ts(tmp_path):
    p = tmp_path / "lab.csv"
    p.write_text("# from the lab\n\ntime,volts,extra,mm\n0,1,x,0\n0.01,2,x,0.5\n0.02,3,x,0.7\n")
    d = load_data(p, t_col="time", u_col="volts", y_col="mm", name="lab run")
    assert d.name == "lab run" and d.Ts == pytest.approx(0.01)
    np.testing.assert_array_equal(d.u, [1, 2, 3])
    np.testing.assert_array_equal(d.y, [0, 0.5, 0.7])
    assert load_data(p, t_col="time", u_col="volts", y_col="mm", ts=0.01).Ts == 0.01
    assert "Ts=0.02 s disagrees" in data_error(
        lambda: load_data(p, t_col="time", u_col="volts", y_col="mm", ts=0.02))
    np.savez(tmp_path / "k.npz", time=d.t, volts=d.u, mm=d.y)
    assert load_data(tmp_path / "k.npz", t_col="time", u_col="volts", y_col="mm").n == 3
    from scipy.io import savemat

    savemat(tmp_path / "k.mat", {"time": d.t, "volts": d.u, "mm": d.y})
    np.testing.assert_array_equal(load_data(tmp_path / "k.mat", t_col="time", u_col="volts", y_col="mm").y, d.y)


# ---------------------------------------------------------- preprocessing
def test_detrend_kinds():
    t = np.arange(100) * TS
    d = IOData(t=t, u=2.0 + 0.0 * t, y=1.0 + 3.0 * t)
    d = d.replace(u=d.u + np.sin(50 * t))
    m = d.detrend("mean")
    assert abs(m.u.mean()) < 1e-12 and abs(m.y.mean()) < 1e-12
    i = d.detrend("initial")
    assert i.u[0] == 0.0 and i.y[0] == 0.0
    lin = d.detrend("linear")
    np.testing.assert_allclose(lin.y, 0.0, atol=1e-12)
    assert d.offsets() == pytest.approx((d.u.mean(), d.y.mean()))
    assert d.y[0] == 1.0  # input untouched
    assert "unknown detrend kind 'median'" in data_error(lambda: d.detrend("median"))


def test_slice_split_and_merge():
    d = record(1000)
    s = d.slice_time(1.0, 2.0)
    assert s.n == 250 and s.t[0] == pytest.approx(1.0) and s.t[-1] == pytest.approx(2.0 - TS)
    assert d.slice_time(None, 1.0).n == 250 and d.slice_time(3.0).n == 250
    est, val = d.split(0.7)
    assert (est.n, val.n) == (700, 300) and val.t[0] == pytest.approx(700 * TS)
    assert est.name == "rec[est]" and val.name == "rec[val]"
    np.testing.assert_array_equal(np.r_[est.u, val.u], d.u)
    ms = merge_experiments(d, record(300, name="b"))
    assert isinstance(ms, ExperimentSet) and len(ms) == 2 and ms.n == 1300 and ms.Ts == pytest.approx(TS)
    assert len(merge_experiments(ms, d)) == 3
    assert [e.name for e in ms] == ["rec", "b"]
    assert "fewer than 2 samples" in data_error(lambda: d.slice_time(10.0, 11.0))
    assert "split fraction" in data_error(lambda: d.split(1.0))
    assert "< 2 samples" in data_error(lambda: record(3).split(0.1))
    assert "different sampling periods" in data_error(lambda: merge_experiments(d, record(50, Ts=0.01, name="fast")))
    assert "different units" in data_error(
        lambda: merge_experiments(d, record(50).replace(units=("s", "V", "um"))))
    assert "cannot merge a list" in data_error(lambda: merge_experiments([d]))
    assert "at least one experiment" in data_error(lambda: ExperimentSet(()))


# ------------------------------------------------------------- bad input
def write(tmp_path, text, name="bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, needles", [
    ("t,u\n0,1\n1,2\n", ["no column 'y' for the output", "the file has: t, u", "--output COL"]),
    ("tt,u,y\n0,1,2\n1,1,2\n", ["no time column (the file has: tt, u, y)", "--time COL", "--time none --ts S"]),
    ("t,u,y\n0,1,2\n0.1,nan,2\n0.2,1,2\n", ["column 'u'", "NaN/inf", "row 1"]),
    ("t,u,y\n0,1,2\n0.1,1,inf\n0.2,1,2\n", ["column 'y'", "NaN/inf", "row 1"]),
    ("t,u,y\n0,1,2\n0.1,1,2\n0.3,1,2\n0.4,1,2\n", ["not uniform", "row 2"]),
    ("t,u,y\n0,1,2\n0.1,1,2\n0.1,1,2\n", ["not increasing", "row 2"]),
    ("t,u,y\n0,1,2\n0.2,1,2\n0.1,1,2\n", ["not increasing", "row 2"]),
    ("t,u,y\n0,1,2\n", ["at least 2 samples, got 1"]),
    ("t,u,y\n", ["at least 2 samples, got 0"]),
    ("# only a comment\n\n", ["empty CSV file"]),
    ("# c\nt,u,y\n0,1,2\n0.1,abc,2\n", ["line 4", "column 'u'", "'abc' is not a number"]),
    ("t,u,y\n0,1,2\n0.1,1\n", ["line 3 has 2 fields, header has 3"]),
])
def test_bad_csv_files(tmp_path, text, needles):
    p = write(tmp_path, text)
    msg = data_error(lambda: load_data(p))
    assert str(p) in msg or "bad" in msg
    for n in needles:
        assert n in msg, msg


def test_bad_iodata_values():
    t = np.arange(5) * 0.1
    assert "mismatched lengths t=5, u=4, y=5" in data_error(lambda: IOData(t=t, u=np.ones(4), y=np.ones(5), name="x"))
    assert data_error(lambda: IOData(t=t, u=np.ones(5), y=np.ones(5), Ts=-1.0)).startswith("data: Ts=-1 s")
    assert "column 'u' is not numeric" in data_error(lambda: IOData(t=t, u=["a"] * 5, y=np.ones(5)))
    assert "x: column 't' has 1 NaN/inf value(s), first at row 3" in data_error(
        lambda: IOData(t=np.r_[t[:3], np.nan, t[4]], u=np.ones(5), y=np.ones(5), name="x"))


def test_bad_npz_and_mat_files(tmp_path):
    np.savez(tmp_path / "a.npz", t=np.arange(3.0), u=np.ones(3))
    assert "no column 'y' for the output; the file has: t, u" in data_error(lambda: load_data(tmp_path / "a.npz"))
    np.savez(tmp_path / "b.npz", t=np.arange(3.0), u=np.ones(3), y=np.ones(4))
    assert "mismatched lengths t=3, u=3, y=4" in data_error(lambda: load_data(tmp_path / "b.npz"))
    (tmp_path / "c.npz").write_bytes(b"not a zip")
    assert "not a readable .npz file" in data_error(lambda: load_data(tmp_path / "c.npz"))
    from scipy.io import savemat

    savemat(tmp_path / "d.mat", {"t": np.arange(3.0), "y": np.ones(3)})
    assert "no column 'u' for the input; the file has: t, y" in data_error(lambda: load_data(tmp_path / "d.mat"))
    (tmp_path / "e.mat").write_bytes(b"\x00" * 10)
    assert "not a readable .mat file" in data_error(lambda: load_data(tmp_path / "e.mat"))


def test_unknown_suffix_and_missing_file(tmp_path):
    p = write(tmp_path, "t,u,y\n", "d.xlsx")
    assert "unknown data format '.xlsx'" in data_error(lambda: load_data(p))
    assert "no such data file" in data_error(lambda: load_data(tmp_path / "none.csv"))
    assert "unknown data format '.json'" in data_error(lambda: save_data(record(), tmp_path / "d.json"))
    assert not (tmp_path / "d.json").exists()
    (tmp_path / "latin.csv").write_bytes("t,u,y\n0,1,\xe9\n".encode("latin-1"))
    assert "not a UTF-8 text CSV file" in data_error(lambda: load_data(tmp_path / "latin.csv"))



def test_a_byte_order_mark_and_a_non_utf8_comment(tmp_path):
    """A UTF-8 file with a byte-order mark reads as without; a comment that is not UTF-8 is refused."""
    (tmp_path / "bom.csv").write_bytes("\ufeff# rig 3\nt,u,y\n0,1,2\n0.5,3,4.5\n# end\n1,5,6\n".encode("utf-8"))
    d = load_data(tmp_path / "bom.csv")
    np.testing.assert_array_equal(np.c_[d.t, d.u, d.y], [[0, 1, 2], [0.5, 3, 4.5], [1, 5, 6]])
    (tmp_path / "latin_comment.csv").write_bytes("t,u,y\n0,1,2\n# caf\xe9\n1,3,4\n".encode("latin-1"))
    assert "not a UTF-8 text CSV file" in data_error(lambda: load_data(tmp_path / "latin_comment.csv"))

def test_check_identification_data():
    d = record(100)
    check_identification_data(d, n_params=9, max_lag=3)
    msg = data_error(lambda: check_identification_data(d, n_params=50, max_lag=3))
    assert "rec: 100 samples are too few for 50 parameters" in msg and "needs at least 103" in msg
    const = d.replace(u=np.full(100, 2.5), name="flat")
    assert "flat: input u is constant (2.5)" in data_error(lambda: check_identification_data(const, 3, 3))
    zero = d.replace(u=np.zeros(100))
    assert "constant" in data_error(lambda: check_identification_data(zero, 3, 3))


def test_failed_save_leaves_nothing(tmp_path):
    with pytest.raises(EapoptError, match="does not exist"):
        save_data(record(), tmp_path / "missing" / "d.csv")
    assert list(tmp_path.iterdir()) == []


def test_the_embedded_data_sets_load():
    from eapopt._util.resources import data_file, data_names

    root = data_file("eap_chirp.csv").parent
    assert data_names() == ["eap_chirp.csv", "eap_chirp_val.csv", "eap_step_val.csv"]
    for name in data_names():
        p = data_file(name)
        assert p.stat().st_size < 1_000_000
        assert "SIMULATED" in p.read_text().splitlines()[0]
        d = load_data(p)
        assert d.n == 7500 and d.Ts == pytest.approx(TS)
        assert np.max(np.abs(d.u)) <= 7.0
    assert "SIMULATED" in (root / "README.md").read_text()


def test_cli_reports_data_errors_in_one_line(tmp_path, capsys):
    # `eapopt fit` is the command that reads data files.
    p = write(tmp_path, "t,u,y\n0,1,2\n0.004,nan,2\n")
    code = main(["fit", str(p), "--out", str(tmp_path / "m.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "NaN/inf" in err[0]
    assert not (tmp_path / "m.json").exists()
