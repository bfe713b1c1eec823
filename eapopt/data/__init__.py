"""Data: input/output records (``iodata``: :class:`IOData`, file formats), the numeric columns of
CSV, ``.npz`` and ``.mat`` files (``tables``), units (``units``), and references and excitation
signals (``signals``)."""
