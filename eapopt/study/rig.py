"""The paper's test rig (Section 2) as a :class:`~eapopt.loop.rig.Rig`: :func:`paper_rig`.

The general :class:`~eapopt.loop.rig.Rig` takes its plant, drive limits, sensor and converters
from the caller (ideal sensor and converters unless told).  This module fills them with the
paper's set-up (see ``docs/rig.md``)::

    PC/DSP --16-bit D/A--> drive (limited to +-7 V) --> EAP strip --> laser sensor
       ^                                                                |
       +---------------------16-bit A/D <---- 1 V per mm <--------------+

* 16-bit D/A and A/D converters (Section 2) over +-10 V: the range is our choice (the paper
  only says "16-bit"; +-10 V is the range of the dSPACE DS1102's converters and of most lab
  DAQ boards);
* the +-7 V drive limit of Section 4;
* the laser sensor (Baumer OADM 20I44, Section 2): 10 um standard deviation, 5 um resolution,
  converted at 1 V per mm (our choice: the paper does not print the sensor's gain);
* the plant: eq. (3) (:func:`eapopt.study.paper_model`) unless another model is given.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from eapopt.study import paper_values as pv

if TYPE_CHECKING:  # imported on use: the CLI reads PAPER_EXCITATION for its help without numpy
    from eapopt.loop.rig import Rig
    from eapopt.models.polynomial import PolynomialModel

__all__ = ["PAPER_RIG", "PAPER_EXCITATION", "paper_rig"]

#: The paper's measurement chain, as :class:`~eapopt.loop.rig.Rig` keyword arguments (lengths in mm).
PAPER_RIG: dict[str, Any] = {
    "u_min": -pv.DRIVE_LIMIT_V,
    "u_max": pv.DRIVE_LIMIT_V,
    "sensor_std_mm": pv.SECTION2["sensor_std_um"] / 1000.0,
    "sensor_resolution_mm": pv.SECTION2["sensor_resolution_um"] / 1000.0,
    "sensor_V_per_mm": 1.0,
    "adc_bits": pv.SECTION2["adc_bits"],
    "adc_range_V": (-10.0, 10.0),
    "dac_bits": pv.SECTION2["dac_bits"],
    "dac_range_V": (-10.0, 10.0),
}


#: The default excitations of ``eapopt rig open-loop``: the paper's chirp (Section 3.1) at the drive
#: limit, and 3 V for the PRBS and the steps (our choice: the level of ``problems/data/eap_step_val.csv``).
PAPER_EXCITATION: dict[str, float] = {
    "f0_hz": pv.CHIRP["f0_hz"],
    "f1_hz": pv.CHIRP["f1_hz"],
    "duration_s": pv.CHIRP["duration_s"],
    "amplitude_V": pv.DRIVE_LIMIT_V,
    "binary_amplitude_V": 3.0,
}


def paper_rig(model: PolynomialModel | None = None, *, seed: int | None = 0, **changes: Any) -> Rig:
    """The paper's rig (see the module docstring) around ``model`` (default eq. (3)).

    Parameters
    ----------
    model : PolynomialModel, optional
        The plant; default :func:`eapopt.study.paper_model`.
    seed : int or None
        Seed of the sensor noise.
    **changes
        Any :class:`~eapopt.loop.rig.Rig` field to change from :data:`PAPER_RIG`, e.g.
        ``adc_bits=None`` for an ideal A/D converter.
    """
    kw = dict(PAPER_RIG)
    kw.update(changes)
    from eapopt.loop.rig import Rig
    from eapopt.study.models import paper_model

    return Rig(model=paper_model() if model is None else model, seed=seed, **kw)
