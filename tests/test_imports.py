"""The import rules of the layout (docs/architecture.md), checked on the source.

* each layer (a subpackage of ``eapopt``) imports only the layers below it (:data:`LAYERS`);
* nothing outside ``eapopt/cli.py`` and ``eapopt/commands/`` imports ``eapopt.commands``;
* nothing outside ``eapopt/study/``, ``eapopt/cli.py``, ``eapopt/commands/``, ``eapopt/app/``
  (the browser tuner, a top layer beside the commands) and ``eapopt/__init__.py`` imports
  ``eapopt.study`` (the paper study stays on top of the
  library, never inside it).

Every ``import`` and ``from ... import`` in every module is read with :mod:`ast`, at any
depth (imports inside functions count too), relative imports resolved.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "eapopt"

#: The rank of every layer (docs/architecture.md): a module imports only its own rank and lower ones.
LAYERS = {
    "eapopt._util": 0, "eapopt.errors": 0,
    "eapopt.data": 1,
    "eapopt.models": 2,
    "eapopt.identification": 3, "eapopt.loop": 3,
    "eapopt.designs": 4, "eapopt.problem": 4,
    "eapopt.tuning": 5, "eapopt.report": 5,
    "eapopt.sweeps": 6,
    "eapopt.study": 7,
    "eapopt.commands": 8, "eapopt.app": 8,
    "eapopt.cli": 9,
    "eapopt": 10,
}


def _module_name(path: Path, root: Path = PKG.parent) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (``from a import b`` gives ``a`` and ``a.b``)."""
    return _imports_at(path, PKG.parent)


def _imports_at(path: Path, root: Path) -> set[str]:
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _sources() -> list[Path]:
    return sorted(PKG.rglob("*.py"))


def _is_under(mod: str, pkg: str) -> bool:
    return mod == pkg or mod.startswith(pkg + ".")


def _violations(target: str, allowed) -> list[str]:
    bad = []
    for path in _sources():
        me = _module_name(path)
        if allowed(me, path):
            continue
        hits = sorted(m for m in imported_modules(path) if _is_under(m, target))
        if hits:
            bad.append(f"{path.relative_to(PKG.parent)} imports {', '.join(hits)}")
    return bad


def test_the_walker_sees_relative_and_nested_imports():
    src = PKG / "commands" / "design.py"
    mods = imported_modules(src)
    assert "eapopt.designs.pole_cancellation" in mods and "eapopt.commands._common" in mods
    assert "eapopt.tuning.convex" in mods  # imported inside run()


def _rank(mod: str) -> int | None:
    best = max((k for k in LAYERS if _is_under(mod, k)), key=len, default=None)
    return None if best is None else LAYERS[best]


def test_every_module_is_in_a_layer_and_imports_no_higher_one():
    bad = []
    for path in _sources():
        me = _module_name(path)
        mine = _rank(me)
        if mine is None or me == "eapopt":
            bad += [] if me == "eapopt" else [f"{me} is in no layer"]
            continue
        for m in sorted(imported_modules(path)):
            r = _rank(m) if m.startswith("eapopt") else None
            if r is not None and r > mine and m not in ("eapopt", "eapopt.__version__"):
                bad.append(f"{me} (rank {mine}) imports {m} (rank {r})")
    assert not bad, "; ".join(bad)


def test_only_the_cli_imports_commands():
    bad = _violations("eapopt.commands",
                      lambda me, _p: me == "eapopt.cli" or _is_under(me, "eapopt.commands"))
    assert not bad, "; ".join(bad)


def test_only_the_study_the_cli_and_the_package_init_import_study():
    bad = _violations("eapopt.study",
                      lambda me, _p: me in ("eapopt", "eapopt.cli") or _is_under(me, "eapopt.study")
                      or _is_under(me, "eapopt.commands") or _is_under(me, "eapopt.app"))
    assert not bad, "; ".join(bad)


@pytest.mark.parametrize("gone", ["eapopt.paper_values", "eapopt.paper_check", "eapopt.reproduce"])
def test_the_paper_modules_live_in_study(gone):
    assert not (PKG / (gone.split(".")[1] + ".py")).exists()
    hits = [str(p.relative_to(PKG.parent)) for p in _sources() if any(_is_under(m, gone) for m in imported_modules(p))]
    assert not hits, hits


@pytest.mark.parametrize("engine", ["distributed", "dask"])
def test_only_the_executor_imports_dask(engine):
    bad = _violations(engine, lambda me, _p: me == "eapopt._util.executor")
    assert not bad, "; ".join(bad)


def test_the_cli_starts_without_dask():
    """dask is optional and slow to import: building the CLI parser must not load it."""
    import subprocess
    import sys

    code = ("import sys; import eapopt.cli as c; c.build_parser(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]"


def test_a_fit_imports_no_scipy():
    """scipy.stats (which scipy.signal imports) takes half a second to import, scipy.special and
    scipy.optimize a third of one each, scipy.linalg a quarter (its array-API layer): the
    identification package, and the fit command on a record of usual length, do without scipy;
    the package alone imports none of its modules (they load with the first name used)."""
    import subprocess
    import sys

    # numpy 1.x imports numpy.ma itself; only an import the fit adds counts
    code = ("import sys, numpy; own = {'numpy.ma'} - set(sys.modules); "
            "from eapopt.cli import main; import eapopt.identification; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')); "
            "print(sorted(m for m in sys.modules if m.startswith('eapopt.identification.'))); "
            "main(['fit', '--quiet']); print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')); "
            "print(sorted(m for m in ('eapopt.identification.experiment', 'eapopt.identification.order_selection', "
            "'numpy.ma') if m in sys.modules and (m in own or not m.startswith('numpy'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "[]" and lines[1] == "[]" and lines[-2] == "[]" and lines[-1] == "[]", out.stdout


def test_the_identification_package_resolves_its_names_on_first_use():
    import eapopt.identification as ident
    from eapopt.identification.experiment import design_experiment
    from eapopt.identification.fitting import fit

    assert ident.fit is fit and ident.design_experiment is design_experiment
    assert set(ident.__all__) <= set(dir(ident))
    for name in ident.__all__:
        assert getattr(ident, name) is not None
    from eapopt.identification import drift  # a submodule, not a name of the table

    assert drift.__name__ == "eapopt.identification.drift"
    assert not hasattr(ident, "no_such_name")


def test_a_subcommand_imports_only_its_own_module():
    import subprocess
    import sys

    code = ("import sys; import eapopt.cli as c; c.build_parser('fit'); "
            "print(sorted(m for m in sys.modules if m.startswith('eapopt.commands.') and not m.rsplit('.', 1)[1].startswith('_')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "['eapopt.commands.fit']"
