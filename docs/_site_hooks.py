"""MkDocs hooks of the docs site (docs/mkdocs.yml).

* ``on_config``: the pages are the files of docs/ itself, where mkdocs.yml lives (mkdocs
  refuses that as ``docs_dir`` when reading the config, so it is set here);
* ``on_files``: the figures of ``results/`` (beside docs/) are part of the site, under
  ``results/``; a page links them as ``../results/NAME.png``, which is right on GitHub too, and
  ``on_page_markdown`` points such links at the site's copy;
* ``on_page_markdown``: the API page's marker becomes one mkdocstrings entry per public name
  of ``eapopt`` (its ``_PUBLIC`` table, by the module that defines each), so the reference
  never lags the package.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

MARKER = "<!-- eapopt:public-api -->"


def on_config(config):
    config.docs_dir = os.path.dirname(os.path.abspath(config.config_file_path))
    return config


def public_api_markdown() -> str:
    """One section per public module, one ``::: path`` entry per public name, errors last."""
    import eapopt

    out = []
    for module, names in eapopt._PUBLIC.items():
        out += [f"## `{module}`", ""]
        for name in names:
            obj = getattr(eapopt, name)
            out += [f"::: {obj.__module__}.{obj.__qualname__}", "    options:", "      heading_level: 3", ""]
    out += ["## Errors (`eapopt.errors`)", ""]
    for name in ("EapoptError", "DataError", "ModelError", "DesignError", "ProblemError", "IdentificationError",
                 "TuningError", "InfeasibleError"):
        out += [f"::: eapopt.errors.{name}", "    options:", "      heading_level: 3", ""]
    return "\n".join(out)


def on_files(files, config):
    from mkdocs.structure.files import File

    results = Path(config.docs_dir).parent / "results"
    for png in sorted(results.glob("*.png")):
        files.append(File(f"results/{png.name}", str(results.parent), config.site_dir, config.use_directory_urls))
    return files


def on_page_markdown(markdown, page, config, files):  # noqa: ARG001 (the hook's signature)
    depth = page.file.src_uri.count("/")
    markdown = re.sub(r"\]\(" + re.escape("../" * (depth + 1)) + r"results/", "](" + "../" * depth + "results/",
                      markdown)
    if MARKER in markdown:
        return markdown.replace(MARKER, public_api_markdown())
    return markdown
