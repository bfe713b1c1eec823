"""eapopt's shipped problem files, data sets and model files (installed as ``eapopt.problem_files``).

This folder is the one copy: ``pyproject.toml`` maps it into the package so that a wheel
carries it, and ``eapopt._util.resources`` finds the files through ``importlib.resources``.
Read ``data/README.md`` for the data sets; ``models/*.json`` are the paper's models
(regenerate with ``python problems/make_data.py``).
"""
