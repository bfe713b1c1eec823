"""Classical designs from a model: the paper's pole-cancellation PID with a phase-margin target
(``pole_cancellation``), and the back-calculation gain of a design that gives none
(``back_calculation``)."""
