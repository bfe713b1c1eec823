"""Problem files: TOML -> :class:`Problem` (``problem_file``), the checks of their tables
(``checks``), a complete problem for any plant (``template``, ``eapopt problem new``) and the
default bounds of the gains (``bounds``)."""
