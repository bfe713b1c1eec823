"""The closed loop: the controller law of eq. (4) and its variants with anti-windup (``pid``), the
exact saturated simulation (``simulation``), loop margins (``stability_margins``), step and load
metrics (``metrics``), sensor noise through the loop (``noise``), closed-loop tests
(``scenarios``), the verification of a design on a model (``evaluation``) and the virtual rig
(``rig``)."""
