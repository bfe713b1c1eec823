"""Base helpers under every layer: atomic file writes (``files``), number and table formatting
(``formatting``), the shipped files (``resources``), the user cache folder (``cache``), CasADi
(``casadi_backend``, the only module that imports it), the sweep executor (``executor``, the only
one that imports dask) and glibc's allocator thresholds for its tasks (``allocator``)."""
