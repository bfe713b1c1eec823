"""The numbers the paper publishes, transcribed as printed (units as in the paper).

Source: the paper's eqs. (2)-(3), Tables 2-4 and Sections 2-5.  These are the reference
values of ``docs/paper-check.md`` and the tests, and the only place the paper's numbers are
written (the rest of :mod:`eapopt.study` builds on them); nothing here is computed.
"""

TS_S = 0.004
#: The drive limit of Section 4 (V): the input is saturated at +-7 V.
DRIVE_LIMIT_V = 7.0
#: Section 2: the laser sensor (Baumer OADM 20I44) and the dSPACE DS1102's converters.
SECTION2 = {
    "sensor_resolution_um": 5.0,
    "sensor_std_um": 10.0,
    "adc_bits": 16,
    "dac_bits": 16,
}
#: Section 3.1 and Fig. 4: the linear chirp of the identification experiment.
CHIRP = {"f0_hz": 0.01, "f1_hz": 1.0, "duration_s": 30.0}
EQ3_NUM = (0.02752, -0.05163, 0.0242, 0.0)
EQ3_DEN = (1.0, -0.9644, -0.9194, 0.8845)
EQ2_A = (1.0, -1.995, -1.034, -0.03881)
EQ2_B = (0.0204, -0.03732, -0.017)
EQ2_C = (1.0, -1.487, 0.5119, -0.06948)

TABLE2 = {
    "Kp": 0.64894,
    "Ki": 11.68817,
    "Kd": 0.00003,
    "kc": 0.66225,
    "pd1": -0.9583,
    "pd2": 0.9279,
    "Ka_without": 0.0,
    "Ka_with": 50.0,
    "target_pm_deg": 60.0,
    "target_crossover_hz": 0.171,
}

#: Table 3, simulated 0.8 mm step (the text says settling "within 5%" and also "2%").
TABLE3 = {
    "no_saturation": {"overshoot_pct": 10.33, "settling_s": 6.26, "rise_s": 1.35},
    "with_saturation": {"overshoot_pct": 3.24, "settling_s": 13.29, "rise_s": 1.69},
    "with_anti_windup": {"overshoot_pct": 1.58, "settling_s": 4.61, "rise_s": 1.69},
}

#: Table 4, experimental 0.8 mm step.
TABLE4 = {
    "with_anti_windup": {"overshoot_pct": 37.1, "settling_s": 1.61, "peak_s": 0.79},
    "without_anti_windup": {"overshoot_pct": 79.7, "settling_s": 1.79, "peak_s": 0.87},
}

SECTION5 = {
    "peak_voltage_reduction_pct": 25.7,
    "overall_voltage_reduction_pct": 16.1,  # abstract and conclusion: 16.3
    "steady_state_u_without_aw_V": 2.2,
    "steady_state_u_with_aw_V": 1.8,
    "back_and_forth_step_mm": 0.8,
    "back_and_forth_period_s": 10.0,
    "back_and_forth_limit_V": 3.0,
    "micro_step_um": 50.0,
    "micro_step_u_span_V": 0.186,
}
RESONANCE_HZ = 2.8


def matching_digits(published: float, computed: float) -> int:
    """Significant digits of ``published`` (as printed) that ``computed`` reproduces.

    The computed value is rounded to the same number of significant digits as the
    printed one, for 1, 2, ... digits; the count is the largest that agrees.
    """
    if published == 0:
        return 0 if computed != 0 else 1
    s = f"{abs(published):.10g}".replace(".", "").lstrip("0").rstrip("0")
    printed = max(1, len(s))
    best = 0
    for d in range(1, printed + 1):
        if float(f"{published:.{d}g}") == float(f"{computed:.{d}g}"):
            best = d
        else:
            break
    return best
