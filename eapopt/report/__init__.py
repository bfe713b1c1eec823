"""Presenting designs: side-by-side comparison tables and figures (``comparison``), the C99
controller export (``c_export``) and the shared figures (``plotting``)."""
