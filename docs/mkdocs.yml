# The docs site: pip install -e '.[docs]' && mkdocs serve -f docs/mkdocs.yml (or build --strict).
# The pages are the files of this folder (docs/), as on GitHub; mkdocs refuses a docs_dir that holds
# its own config file, so the hook sets docs_dir to this folder once the config is read.
site_name: eapopt
site_description: Optimisation-based identification and PID/anti-windup design for smart-material actuators
docs_dir: examples            # any existing child folder: the hook replaces it with docs/
site_dir: ../.site
hooks:
  - _site_hooks.py
exclude_docs: |
  mkdocs.yml
  _site_hooks.py
  examples/*.py
  notebooks/.ipynb_checkpoints/
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
plugins:
  - search
  - mkdocs-jupyter:
      execute: false            # the notebooks are saved executed (CI runs them: tests/test_docs_site.py)
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
nav:
  - Home: index.md
  - User guide:
      - Getting started: getting-started.md
      - User guide: user-guide.md
      - The browser tuner: app.md
      - Problem files: problem-file.md
      - Identification: identification.md
      - Comparing designs: comparison.md
      - Export to C: export.md
      - At scale: scale.md
      - Notebooks:
          - "Your actuator: data to C": notebooks/own-actuator.ipynb
          - Comparing designs: notebooks/compare-designs.ipynb
  - Method:
      - The method: method.md
      - Tuning benchmarks: benchmarks.md
  - The paper:
      - Paper check: paper-check.md
      - Eq. (2) against eq. (3): eq2-vs-eq3.md
      - The virtual rig: rig.md
  - Reference:
      - API: reference.md
      - Glossary: glossary.md
      - Architecture: architecture.md
