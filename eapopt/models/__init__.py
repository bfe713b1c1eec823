"""Models: discrete-time polynomial models in ``q^-1`` (``polynomial``: :class:`PolynomialModel`,
its JSON file, python-control interop)."""
