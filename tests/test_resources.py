"""The shipped files (problems/, installed as eapopt.problem_files) and how they are found."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from eapopt._util import resources as res
from eapopt.errors import DataError, EapoptError, ModelError, ProblemError
from eapopt.models.polynomial import load_model
from eapopt.study import paper_eq2_model, paper_model
from eapopt.study.models import MODEL_FILES, model_file_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_folder_is_where_importlib_resources_finds_the_package(monkeypatch):
    from importlib import resources

    assert res.shipped_folder() == Path(str(resources.files(res.PACKAGE)))
    monkeypatch.setattr(res, "PACKAGE", "eapopt.no_such_package")
    res.shipped_folder.cache_clear()
    try:
        with pytest.raises(EapoptError, match="not installed"):
            res.shipped_folder()
    finally:
        monkeypatch.undo()
        res.shipped_folder.cache_clear()
    assert res.shipped_folder().resolve() == (ROOT / "problems").resolve()


def test_the_shipped_folder_is_the_repositorys_problems_folder():
    """One copy: in a checkout (editable install) the package is problems/ itself."""
    assert res.shipped_folder().resolve() == (ROOT / "problems").resolve()
    assert res.problem_names() == ["paper", "paper-robust"]
    assert res.data_names() == ["eap_chirp.csv", "eap_chirp_val.csv", "eap_step_val.csv"]
    assert res.model_names() == ["paper-eq2", "paper-eq3"]
    assert res.problem_file("paper") == res.problem_file("paper.toml") == res.shipped_folder() / "paper.toml"
    assert res.data_file("eap_chirp.csv").stat().st_size > 100_000


@pytest.mark.parametrize("lookup, error, needle", [
    (lambda: res.problem_file("nope"), ProblemError, "has: paper, paper-robust"),
    (lambda: res.data_file("nope.csv"), DataError, "shipped: eap_chirp.csv, eap_chirp_val.csv, eap_step_val.csv"),
    (lambda: res.model_file("paper-eq4"), ModelError, "has: paper-eq2, paper-eq3"),
])
def test_unknown_names_raise_typed_one_line_errors_listing_what_exists(lookup, error, needle):
    with pytest.raises(error) as ei:
        lookup()
    assert isinstance(ei.value, EapoptError) and needle in str(ei.value) and "\n" not in str(ei.value)


@pytest.mark.parametrize("name, make", [("paper-eq3", paper_model), ("paper-eq2", paper_eq2_model)])
def test_shipped_model_files_are_the_study_models_exactly(name, make):
    m = load_model(res.model_file(name))
    assert m == make()  # every field, coefficient for coefficient (noise variance: nan in both)
    assert m.A == make().A and m.B == make().B and m.C == make().C and m.Ts == make().Ts == 0.004
    assert res.model_file(name).read_text(encoding="utf-8") == model_file_text(name)


def test_problem_files_name_their_plant_through_the_shipped_models():
    from eapopt.problem.problem_file import load_problem

    for name in res.problem_names():
        p = load_problem(res.problem_file(name))
        assert p.plant.model in MODEL_FILES and p.model == MODEL_FILES[p.plant.model]()


def test_shipped_files_are_what_make_data_writes(capsys):
    """problems/data/*.csv and problems/models/*.json regenerate byte for byte."""
    from eapopt.problem_files import make_data

    assert make_data.main(["--check"]) == 0
    out = capsys.readouterr().out
    assert out.count("ok ") == 5 and "DIFFERS" not in out


def test_pyproject_ships_every_package_and_the_problem_files():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    have = {".".join(p.relative_to(ROOT).parent.parts) for p in (ROOT / "eapopt").rglob("__init__.py")}
    assert set(cfg["packages"]) == have | {"eapopt.problem_files"}
    assert cfg["package-dir"] == {"eapopt.problem_files": "problems"}
    data = cfg["package-data"]["eapopt.problem_files"]
    for f in (ROOT / "problems").rglob("*"):
        if f.is_file() and f.suffix in (".toml", ".csv", ".json") or f.name == "README.md":
            rel = f.relative_to(ROOT / "problems")
            assert any(rel.match(pat) for pat in data), rel
