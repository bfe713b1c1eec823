"""The docs site builds with ``mkdocs build --strict`` and its API page renders every public name;
the notebooks under docs/notebooks run without an error (nbmake).  Marked ``docs`` (CI: ``-m docs``);
skipped without the ``[docs]`` extra unless ``EAPOPT_REQUIRE_DOCS=1``."""

from __future__ import annotations

import html
import importlib.util
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.docs

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _need(*mods: str) -> None:
    missing = [m for m in mods if importlib.util.find_spec(m) is None]
    if missing:
        if os.environ.get("EAPOPT_REQUIRE_DOCS") == "1":
            pytest.fail(f"EAPOPT_REQUIRE_DOCS=1 but {', '.join(missing)} missing (pip install -e '.[docs]')")
        pytest.skip(f"{', '.join(missing)} not installed (pip install -e '.[docs]')")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    _need("mkdocs", "material", "mkdocstrings_handlers")
    out = tmp_path_factory.mktemp("site")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(DOCS / "mkdocs.yml"),
                          "-d", str(out)], capture_output=True, text=True, timeout=900,
                         env=dict(os.environ, NO_MKDOCS_2_WARNING="1"), cwd=out)  # caches go to the temp folder
    assert run.returncode == 0, run.stderr[-3000:]
    return out


def test_every_page_of_the_navigation_is_built(site):
    for page in ("user-guide", "method", "paper-check", "scale", "app", "reference", "notebooks/own-actuator",
                 "notebooks/compare-designs"):
        assert (site / page / "index.html").is_file(), page


def test_the_api_page_renders_every_public_name_with_its_parameters(site):
    import eapopt

    text = (site / "reference" / "index.html").read_text(encoding="utf-8")
    missing, no_params = [], []
    for name in eapopt.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(eapopt, name)
        ident = f"{obj.__module__}.{obj.__qualname__}"
        m = re.search(f'id="{re.escape(ident)}"', text)
        if m is None:
            missing.append(ident)
            continue
        if inspect.isfunction(obj) and [p for p in inspect.signature(obj).parameters if p not in ("self",)]:
            section = text[m.end():m.end() + 20000]
            nxt = re.search(r'<div class="doc doc-object doc-(function|class)">', section)
            section = section[:nxt.start()] if nxt else section
            first = next(iter(inspect.signature(obj).parameters))
            if "Parameters" not in section and "Parameters:" not in html.unescape(section) or first not in section:
                no_params.append(ident)
    assert not missing, f"not on the API page: {missing}"
    assert not no_params, f"rendered without their parameters: {no_params}"


@pytest.mark.parametrize("notebook", sorted(p.name for p in (DOCS / "notebooks").glob("*.ipynb")))
def test_the_notebook_runs(notebook, tmp_path):
    _need("nbmake", "ipykernel")
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--nbmake",
                          "--nbmake-timeout=900", "-o", "addopts=", str(DOCS / "notebooks" / notebook)],
                         capture_output=True, text=True, timeout=1200, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:]
