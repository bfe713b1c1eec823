"""Export a designed PID + saturation + anti-windup controller as dependency-free C99.

:func:`export_c` turns a :class:`eapopt.loop.pid.PID` into a header and a source
file for a DSP board: a state struct, ``<prefix>_init``, ``<prefix>_start`` and two step functions.

Every signal at the interface is absolute: the set-point ``r`` and the measurement ``ym`` in the
plant's output unit, the returned drive in its input unit.  The law acts on the deviations from
the design's operating point (``PID.offsets``, the model's ``offsets``): it sees ``r - Y0`` and
``ym - Y0`` and returns ``U0 + usat`` (``U0 = Y0 = 0`` for a plant about the origin, where the
code computes exactly what it did before offsets existed).

``<prefix>_start(state, r, ym, u_now)``
    A bumpless start from where the plant is: the integrator takes the value that makes the
    first step return ``u_now`` (the drive the plant is at) for this ``r`` and ``ym``, the
    derivative starts without a kick.

``<prefix>_step(state, r, ym)``
    The law as a board runs it: the measurement ``ym`` is sampled *before* the
    input is computed, so the controller sees no direct feedthrough (``b0 = 0``).
    Returns the applied (saturated) input.  Bit-for-bit the same arithmetic as
    :func:`eapopt.loop.pid.pid_step` with ``b0 = 0`` (in double precision).

A design with a ``compensator`` (:mod:`eapopt.loop.compensation`) gets the tables of the PI
operator and of its inverse, their play states in the state struct, and step functions that
return the drive after the inverse and the drive limits, as :func:`eapopt.loop.simulation.simulate`
computes it.

``<prefix>_step_feedthrough(state, r, y_free, b0, &u, &ym)``
    The same law with the algebraic loop through a plant feedthrough ``b0``
    solved exactly, as :func:`eapopt.loop.pid.pid_step` does: for checking the C
    code sample for sample against :func:`eapopt.loop.simulation.simulate` (or for a
    hardware-in-the-loop plant simulated on the board).

The law coefficients of :func:`eapopt.loop.pid.law_coefficients` are baked in as
literals: ``%.17g`` for double (they read back as the very same doubles), the
float32-rounded value with ``%.9g`` and an ``f`` suffix for float (it reads back as
exactly that float).  The code needs no library at all (no ``<math.h>``): infinite
drive limits are compile-time flags (``<PREFIX>_HAS_U_MIN``/``_HAS_U_MAX``) that
remove the clipping, not ``HUGE_VAL``.  The output is deterministic (no date).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eapopt._util.files import atomic_write_text, ensure_writable_dir
from eapopt.data.units import controller_gain_units, suffix
from eapopt.errors import DesignError, EapoptError
from eapopt.loop.pid import PID, law_coefficients

__all__ = ["CCode", "export_c", "PRECISIONS", "c_literal"]

#: Floating-point types the generated code can use.
PRECISIONS = ("double", "float")

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split()
)
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class CCode:
    """Generated C99 code of one controller.

    Attributes
    ----------
    prefix : str
        Prefix of every generated name and of the file names.
    precision : {"double", "float"}
        The floating-point type of the generated code.
    header, source : str
        Text of ``<prefix>.h`` and ``<prefix>.c``.
    design : PID
        The exported design.
    """

    prefix: str
    precision: str
    header: str
    source: str
    design: PID

    @property
    def header_name(self) -> str:
        return f"{self.prefix}.h"

    @property
    def source_name(self) -> str:
        return f"{self.prefix}.c"

    def write(self, folder: str | os.PathLike = ".") -> tuple[Path, Path]:
        """Write ``<prefix>.h`` and ``<prefix>.c`` into ``folder`` (created if needed).

        Each file is written atomically; if the second write fails, the first is
        rolled back, so a failed call leaves the folder as it was.

        Returns
        -------
        (header_path, source_path)

        Raises
        ------
        EapoptError
            The folder cannot be created or written.
        """
        d = ensure_writable_dir(folder)
        h, c = d / self.header_name, d / self.source_name
        old = h.read_text(encoding="utf-8") if h.is_file() else None
        atomic_write_text(h, self.header)
        try:
            atomic_write_text(c, self.source)
        except BaseException:
            try:
                if old is None:
                    h.unlink()
                else:
                    atomic_write_text(h, old)
            except (OSError, EapoptError):
                pass
            raise
        return h, c

    def to_dict(self) -> dict:
        return {"prefix": self.prefix, "precision": self.precision, "files": [self.header_name, self.source_name],
                "design": self.design.to_dict()}


def c_literal(x: float, precision: str = "double") -> str:
    """A C floating literal that reads back as exactly ``x`` in ``precision``.

    Double: ``%.17g`` (round-trips every double).  Float: ``x`` rounded to float32
    first, printed with ``%.9g`` (round-trips every float) and suffixed ``f``.
    """
    x = float(x)
    if not math.isfinite(x):
        raise DesignError(f"cannot write the non-finite value {x} as a C literal")
    if precision == "float":
        x32 = np.float32(x)
        if not np.isfinite(x32):
            raise DesignError(f"{x:g} overflows single precision")
        s = "%.9g" % float(x32)
    else:
        s = "%.17g" % x
    if not any(ch in s for ch in ".e"):
        s += ".0"
    return s + ("f" if precision == "float" else "")


def _check_prefix(prefix: str) -> str:
    if not isinstance(prefix, str) or not _IDENT.match(prefix):
        raise DesignError(f"C prefix {prefix!r} is not a C identifier (letters, digits, _; not starting with a digit)")
    if prefix in _C_KEYWORDS:
        raise DesignError(f"C prefix {prefix!r} is a reserved word")
    if len(prefix) > 40:
        raise DesignError(f"C prefix {prefix!r} is too long (at most 40 characters)")
    return prefix


def _comment_text(s: str) -> str:
    """``s`` made safe inside a C block comment (printable ASCII, no ``*/``)."""
    s = "".join(ch if " " <= ch <= "~" else "?" for ch in str(s))
    return s.replace("*/", "* /")


def export_c(pid: PID, *, precision: str = "double", prefix: str = "eapopt_pid",
             units: tuple[str, str] = ("", "")) -> CCode:
    """Generate C99 code of ``pid`` (law, saturation, anti-windup).

    Parameters
    ----------
    pid : PID
        The design (any law option: ``Tf``, ``b``, ``c``, every anti-windup scheme,
        finite, one-sided or infinite drive limits).
    precision : {"double", "float"}
        The C type of every signal, state and coefficient.
    prefix : str
        A C identifier: the names ``<prefix>_state``, ``<prefix>_init``, ``<prefix>_start``,
        ``<prefix>_step``, ``<prefix>_step_feedthrough`` and the files
        ``<prefix>.h``, ``<prefix>.c``.
    units : (str, str)
        The plant's input and output units, for the comments (``("V", "um")``; a design
        JSON's ``units`` field, :func:`eapopt.loop.pid.design_units_of`); not stated by default.

    Returns
    -------
    CCode

    Raises
    ------
    DesignError
        Unknown precision, bad prefix, a value that does not fit the precision.
    """
    if not isinstance(pid, PID):
        raise DesignError(f"export_c needs a PID design, got {type(pid).__name__}")
    if precision not in PRECISIONS:
        raise DesignError(f"unknown precision {precision!r}; use one of {', '.join(PRECISIONS)}")
    prefix = _check_prefix(prefix)
    return CCode(prefix=prefix, precision=precision, header=_header(pid, precision, prefix, units),
                 source=_source(pid, precision, prefix, units), design=pid)


# ------------------------------------------------------------------ text
def _banner(pid: PID, precision: str, prefix: str, units: tuple[str, str]) -> str:
    from eapopt import __version__

    co = law_coefficients(pid)

    def g(x: float) -> str:  # shortest text that reads back as the same double
        return repr(float(x)) if math.isfinite(x) else ("+inf" if x > 0 else "-inf")

    u_unit, y_unit = units
    gu = controller_gain_units(u_unit, y_unit)
    lo_abs, hi_abs = pid.absolute_limits
    lim = (f"[{g(lo_abs)}, {g(hi_abs)}]{suffix(u_unit)} absolute" if pid.saturates else "none (no saturation)")
    deriv = ("eq. (4): (2*Kd/Ts)*(z-1)/(z+1), pole at z = -1" if pid.Tf == 0
             else f"filtered, Kd*s/(Tf*s+1) by the bilinear transform, pole at z = {co.alpha:.17g}")
    aw = {"back-calculation": "back-calculation: I += Ts*(Ki*e + Ka*(usat - u))",
          "none": "none: I += Ts*Ki*e",
          "clamping": "clamping (conditional integration): I += Ts*Ki*e unless saturated and e pushes further"}
    lines = [
        f"{prefix}: PID + saturation + anti-windup controller, C99, {precision} precision.",
        f"Generated by eapopt {__version__} (eapopt.report.c_export); do not edit: regenerate with",
        "`eapopt export DESIGN.json --c`.",
        "",
        f"Design: method {_comment_text(pid.method)!r}"
        + (f", name {_comment_text(pid.name)!r}" if pid.name else "") + f", law {pid.law}",
        f"  Kp = {g(pid.Kp)}{suffix(gu['Kp'])}",
        f"  Ki = {g(pid.Ki)}{suffix(gu['Ki'])}",
        f"  Kd = {g(pid.Kd)}{suffix(gu['Kd'])}",
        f"  Ka = {g(pid.Ka)} 1/s",
        f"  Ts = {g(pid.Ts)} s",
        f"  Tf = {g(pid.Tf)} s, set-point weights b = {g(pid.b)}, c = {g(pid.c)}",
        f"  drive limits: {lim}",
        f"  operating point: U0 = {g(pid.offsets[0])}{suffix(u_unit)}, Y0 = {g(pid.offsets[1])}{suffix(y_unit)} "
        "(r, ym, and the returned drive are absolute; the law acts on deviations from these)",
        f"  anti-windup: {aw[pid.antiwindup]}",
        f"  derivative: {deriv}",
        *([] if pid.compensator is None else [
            f"  compensator: the inverse of a Prandtl-Ishlinskii hysteresis of {pid.compensator.n_plays} plays;",
            "    the law sees the limits Gamma(u_min), Gamma(u_max) of this sample and its output v",
            "    drives usat = clip(Gamma^-1[v], u_min, u_max)"]),
        "",
        "Law, per sample k, on deviations (r = r_abs - Y0 reference and ym = ym_abs - Y0 measurement in the "
        "plant's output unit" + (f" ({y_unit})" if y_unit else "") + ", u/usat in its input unit"
        + (f" ({u_unit})" if u_unit else "") + ", the board's drive U0 + usat):",
        "  u[k]    = Kp*(b*r - ym) + I[k] + D[k]",
        "  D[k]    = alpha*D[k-1] + beta*((c*r - ym)[k] - (c*r - ym)[k-1])",
        "  usat[k] = clip(u[k], u_min, u_max)   (u_min, u_max: the drive limits less U0)",
        "  alpha = (2Tf - Ts)/(2Tf + Ts), beta = 2Kd/(2Tf + Ts)",
        "Call the step function once every Ts seconds: from rest at the operating point after init, or",
        "from where the plant is after start (bumpless).",
    ]
    return "/*\n" + "\n".join((" * " + ln).rstrip() for ln in lines) + "\n */\n"


def _header(pid: PID, precision: str, prefix: str, units: tuple[str, str]) -> str:
    P = prefix.upper()
    R = f"{prefix}_real"
    lit = lambda x: c_literal(x, precision)  # noqa: E731
    has_min, has_max = math.isfinite(pid.u_min), math.isfinite(pid.u_max)
    out = [_banner(pid, precision, prefix, units)]
    out.append(f"#ifndef {P}_H\n#define {P}_H\n\n#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n")
    out.append(f"/* The floating-point type of every signal and state. */\ntypedef {precision} {R};\n\n")
    out.append("/* Design parameters (for reference; the law uses the coefficients in the .c file). */\n")
    gu = controller_gain_units(*units)
    for name, v, unit in (("TS", pid.Ts, "s"), ("KP", pid.Kp, gu["Kp"]), ("KI", pid.Ki, gu["Ki"]),
                          ("KD", pid.Kd, gu["Kd"]), ("KA", pid.Ka, "1/s"), ("TF", pid.Tf, "s"),
                          ("SETPOINT_B", pid.b, ""), ("SETPOINT_C", pid.c, "")):
        out.append(f"#define {P}_{name} ({lit(v)})" + (f" /* {unit} */" if unit else "") + "\n")
    out.append(f"\n/* Operating point: the absolute drive U0 and output Y0 the law's deviations are measured from. */\n"
               f"#define {P}_U0 ({lit(pid.offsets[0])})" + (f" /* {units[0]} */" if units[0] else "") + "\n"
               f"#define {P}_Y0 ({lit(pid.offsets[1])})" + (f" /* {units[1]} */" if units[1] else "") + "\n\n")
    out.append(f"#define {P}_ANTIWINDUP \"{pid.antiwindup}\"\n")
    out.append(f"#define {P}_ANTIWINDUP_{pid.antiwindup.upper().replace('-', '_')} 1\n\n")
    out.append(f"/* Drive limits{' (' + units[0] + ')' if units[0] else ''}: U_MIN, U_MAX of the deviation u - U0 "
               "(the law's), DRIVE_MIN, DRIVE_MAX absolute. An infinite limit has no macro: "
               "its flag is 0 and no clipping is done. */\n")
    out.append(f"#define {P}_HAS_U_MIN {int(has_min)}\n#define {P}_HAS_U_MAX {int(has_max)}\n")
    out.append(f"#define {P}_SATURATES {int(has_min or has_max)}\n")
    lo_abs, hi_abs = pid.absolute_limits
    if has_min:
        out.append(f"#define {P}_U_MIN ({lit(pid.u_min)})\n#define {P}_DRIVE_MIN ({lit(lo_abs)})\n")
    if has_max:
        out.append(f"#define {P}_U_MAX ({lit(pid.u_max)})\n#define {P}_DRIVE_MAX ({lit(hi_abs)})\n")
    comp_fields = ""
    if pid.compensator is not None:
        n = pid.compensator.n_plays
        out.append(f"\n/* Hysteresis compensator: the inverse of a Prandtl-Ishlinskii operator of {n} plays\n"
                   "   between the law and the drive limits (eapopt.loop.compensation). */\n"
                   f"#define {P}_HAS_COMPENSATOR 1\n#define {P}_N_PLAYS {n}\n")
        comp_fields = (f"    {R} fwd[{P}_N_PLAYS]; /* play states of the compensated hysteresis Gamma */\n"
                       f"    {R} inv[{P}_N_PLAYS]; /* play states of its inverse */\n")
    else:
        out.append(f"\n#define {P}_HAS_COMPENSATOR 0\n")
    out.append(
        f"""
/* Controller memory between samples. */
typedef struct {{
    {R} integ;   /* integrator I[k] (input unit) */
    {R} deriv;   /* derivative term D[k-1] (input unit) */
    {R} ed_prev; /* derivative error c*r - ym of the previous sample (output unit) */
{comp_fields}}} {prefix}_state;

/* Reset to rest at the operating point (all zero): the state the Python simulation starts from. */
void {prefix}_init({prefix}_state *s);

/* Bumpless start from where the plant is: after it, a step with this set-point r and
   measurement ym (absolute) returns u_now, the drive the plant is at (within the limits). */
void {prefix}_start({prefix}_state *s, {R} r, {R} ym, {R} u_now);

/* One sample on a board: ym measured before the input is computed (no feedthrough
   seen by the controller); r and ym absolute. Returns the absolute drive U0 + usat to
   write to the DAC. */
{R} {prefix}_step({prefix}_state *s, {R} r, {R} ym);

/* One sample with the algebraic loop through a plant feedthrough b0 solved exactly
   (ym = y_free + b0*usat, y_free absolute), as eapopt.loop.simulation.simulate does; for
   verification and hardware-in-the-loop. Needs 1 + (Kp + beta)*b0 > 0. Returns the absolute
   drive U0 + usat; u_out receives the unsaturated U0 + u and ym_out the measurement (either
   may be NULL). */
{R} {prefix}_step_feedthrough({prefix}_state *s, {R} r, {R} y_free,
        {R} b0, {R} *u_out, {R} *ym_out);

#ifdef __cplusplus
}}
#endif

#endif /* {P}_H */
"""
    )
    return "".join(out)


def _source(pid: PID, precision: str, prefix: str, units: tuple[str, str]) -> str:
    P = prefix.upper()
    R = f"{prefix}_real"
    co = law_coefficients(pid)
    lit = lambda x: c_literal(x, precision)  # noqa: E731
    zero = lit(0.0)
    aw = pid.antiwindup
    coef = [("KP", co.kp, "Kp"), ("KI_TS", co.ki_ts, "Ki*Ts"), ("ALPHA", co.alpha, "derivative pole"),
            ("BETA", co.beta, "2*Kd/(2*Tf + Ts)"), ("BW", co.b, "set-point weight b"),
            ("CW", co.c, "set-point weight c"), ("G", co.kp + co.beta, "Kp + beta (feedthrough loop gain)")]
    if aw == "back-calculation":
        coef.insert(2, ("KA_TS", co.ka_ts, "Ka*Ts"))
    out = [_banner(pid, precision, prefix, units), f'#include "{prefix}.h"\n\n',
           "/* Law coefficients (eapopt.loop.pid.law_coefficients), exact in this precision. */\n"]
    for name, v, what in coef:
        out.append(f"#define {P}_COEF_{name} ({lit(v)}) /* {what} */\n")
    out.append("\n")
    # clip = min(max(u, lo), hi), exactly as NumpyOps.clip
    out.append(f"/* usat = min(max(u, u_min), u_max); an infinite side is skipped. */\n"
               f"static {R} {prefix}_sat({R} u)\n{{\n")
    out.append(f"#if {P}_HAS_U_MIN\n    if ({P}_U_MIN > u) u = {P}_U_MIN;\n#endif\n")
    out.append(f"#if {P}_HAS_U_MAX\n    if ({P}_U_MAX < u) u = {P}_U_MAX;\n#endif\n")
    out.append("    return u;\n}\n\n")
    if pid.compensator is not None:
        out.append(_compensator_source(pid, precision, prefix))
        if aw == "clamping":
            out.append(_pushing_source(prefix, R, zero, "lo", "hi"))
    elif aw == "clamping":
        out.append(_pushing_source(prefix, R, zero, f"{P}_U_MIN", f"{P}_U_MAX"))
    if aw == "back-calculation":
        integ = f"s->integ + inc + {P}_COEF_KA_TS * (usat - u)"
    elif aw == "none":
        integ = "s->integ + inc"
    elif pid.compensator is not None:
        integ = f"{prefix}_pushing(u, inc, lo, hi) ? s->integ : s->integ + inc"
    else:
        integ = f"{prefix}_pushing(u, inc) ? s->integ : s->integ + inc"
    # the state update, shared by both step functions
    update = f"""    e = r - ym;
    ed = {P}_COEF_CW * r - ym;
    inc = {P}_COEF_KI_TS * e;
    s->integ = {integ};
    s->deriv = {P}_COEF_ALPHA * s->deriv + {P}_COEF_BETA * (ed - s->ed_prev);
    s->ed_prev = ed;
"""
    cu = (f"{P}_COEF_KP * ({P}_COEF_BW * r - {{y}}) + s->integ + {P}_COEF_ALPHA * s->deriv"
          f"\n        + {P}_COEF_BETA * ({P}_COEF_CW * r - {{y}} - s->ed_prev)")
    if pid.compensator is not None:
        out.append(_compensated_steps(precision, prefix, cu, update))
        return "".join(out)
    out.append(
        f"""void {prefix}_init({prefix}_state *s)
{{
    s->integ = {zero};
    s->deriv = {zero};
    s->ed_prev = {zero};
}}

void {prefix}_start({prefix}_state *s, {R} r, {R} ym, {R} u_now)
{{
    r = r - {P}_Y0;
    ym = ym - {P}_Y0;
    s->deriv = {zero};
    s->ed_prev = {P}_COEF_CW * r - ym;
    s->integ = (u_now - {P}_U0) - {P}_COEF_KP * ({P}_COEF_BW * r - ym);
}}

{R} {prefix}_step({prefix}_state *s, {R} r, {R} ym)
{{
    {R} u, usat, e, ed, inc;
    r = r - {P}_Y0;
    ym = ym - {P}_Y0;
    u = {cu.format(y="ym")};
    usat = {prefix}_sat(u);
{update}    return {P}_U0 + usat;
}}

{R} {prefix}_step_feedthrough({prefix}_state *s, {R} r, {R} y_free,
        {R} b0, {R} *u_out, {R} *ym_out)
{{
    {R} c_u, u, usat, ym, e, ed, inc;
    r = r - {P}_Y0;
    y_free = y_free - {P}_Y0;
    /* u + G*b0*sat(u) = c_u is strictly increasing in u when 1 + G*b0 > 0:
       solve it unsaturated, clip, then recover u (eapopt.loop.pid.pid_step). */
    c_u = {cu.format(y="y_free")};
    usat = {prefix}_sat(c_u / ({lit(1.0)} + {P}_COEF_G * b0));
    ym = y_free + b0 * usat;
    u = c_u - {P}_COEF_G * b0 * usat;
{update}    if (u_out) *u_out = {P}_U0 + u;
    if (ym_out) *ym_out = {P}_Y0 + ym;
    return {P}_U0 + usat;
}}
"""
    )
    return "".join(out)


def _pushing_source(prefix: str, R: str, zero: str, lo: str, hi: str) -> str:
    """The clamping test, against the fixed limits (macros) or the compensated ones (arguments)."""
    P = prefix.upper()
    args = "" if lo.startswith(P) else f", {R} lo, {R} hi"
    voids = "" if not args else "    (void)lo;\n    (void)hi;\n"
    return (f"/* Conditional integration: 1 when u is beyond a limit and inc pushes further. */\n"
            f"static int {prefix}_pushing({R} u, {R} inc{args})\n{{\n    (void)u;\n    (void)inc;\n{voids}"
            f"#if {P}_HAS_U_MAX\n    if (u > {hi}) return inc > {zero};\n#endif\n"
            f"#if {P}_HAS_U_MIN\n    if (u < {lo}) return inc < {zero};\n#endif\n"
            "    return 0;\n}\n\n")


def _compensator_source(pid: PID, precision: str, prefix: str) -> str:
    """The operator tables, one PI sample (``PIOperator.step``) and the clip between moving limits."""
    P = prefix.upper()
    R = f"{prefix}_real"
    op = pid.compensator
    inv = op.inverse()

    def table(name: str, values, what: str) -> str:
        return (f"static const {R} {prefix}_{name}[{P}_N_PLAYS] = {{"
                + ", ".join(c_literal(v, precision) for v in values) + f"}}; /* {what} */\n")

    zero = c_literal(0.0, precision)
    return (
        "/* The hysteresis Gamma the design compensates and its closed-form inverse\n"
        "   (eapopt.models.hysteresis.PIOperator.inverse): thresholds r_i, weights w_i. */\n"
        + table("fwd_r", op.thresholds, "Gamma: thresholds")
        + table("fwd_w", op.weights, "Gamma: weights")
        + table("inv_r", inv.thresholds, "inverse: thresholds")
        + table("inv_w", inv.weights, "inverse: weights")
        + f"""
/* One sample of a PI operator, sum_i w_i z_i with z_i = min(u + r_i, max(u - r_i, z_i)),
   summed in play order (eapopt.models.hysteresis.PIOperator.step). The states z advance
   only when advance is 1. */
static {R} {prefix}_pi(const {R} *thr, const {R} *w, {R} *z, {R} u, int advance)
{{
    {R} g = {zero}, a, zi;
    int i;
    for (i = 0; i < {P}_N_PLAYS; i++) {{
        a = u - thr[i];
        zi = z[i] < a ? a : z[i];
        a = u + thr[i];
        zi = a < zi ? a : zi;
        g += zi * w[i];
        if (advance) z[i] = zi;
    }}
    return g;
}}

/* The law's output clipped to what Gamma delivers this sample at the drive limits. */
static {R} {prefix}_clip({R} u, {R} lo, {R} hi)
{{
    (void)lo;
    (void)hi;
#if {P}_HAS_U_MIN
    if (lo > u) u = lo;
#endif
#if {P}_HAS_U_MAX
    if (hi < u) u = hi;
#endif
    return u;
}}

"""
    )


def _compensated_steps(precision: str, prefix: str, cu: str, update: str) -> str:
    """``_init``, ``_step`` and ``_step_feedthrough`` of a design with a compensator.

    As ``eapopt.loop.simulation`` runs it: moving limits, the law, the inverse, the drive limits.
    """
    P = prefix.upper()
    R = f"{prefix}_real"
    lit = lambda x: c_literal(x, precision)  # noqa: E731
    zero = lit(0.0)
    limits = f"""    lo = {zero};
    hi = {zero};
#if {P}_HAS_U_MIN
    lo = {prefix}_pi({prefix}_fwd_r, {prefix}_fwd_w, s->fwd, {P}_U_MIN, 0);
#endif
#if {P}_HAS_U_MAX
    hi = {prefix}_pi({prefix}_fwd_r, {prefix}_fwd_w, s->fwd, {P}_U_MAX, 0);
#endif
"""
    drive = f"""    d = {prefix}_sat({prefix}_pi({prefix}_inv_r, {prefix}_inv_w, s->inv, usat, 1));
    (void){prefix}_pi({prefix}_fwd_r, {prefix}_fwd_w, s->fwd, d, 1);
"""
    return f"""void {prefix}_init({prefix}_state *s)
{{
    int i;
    s->integ = {zero};
    s->deriv = {zero};
    s->ed_prev = {zero};
    for (i = 0; i < {P}_N_PLAYS; i++) {{
        s->fwd[i] = {zero};
        s->inv[i] = {zero};
    }}
}}

{R} {prefix}_step({prefix}_state *s, {R} r, {R} ym)
{{
    {R} u, usat, e, ed, inc, lo, hi, d;
{limits}    u = {cu.format(y="ym")};
    usat = {prefix}_clip(u, lo, hi);
{update}{drive}    return d;
}}

{R} {prefix}_step_feedthrough({prefix}_state *s, {R} r, {R} y_free,
        {R} b0, {R} *u_out, {R} *ym_out)
{{
    {R} c_u, u, usat, ym, e, ed, inc, lo, hi, d;
{limits}    c_u = {cu.format(y="y_free")};
    usat = {prefix}_clip(c_u / ({lit(1.0)} + {P}_COEF_G * b0), lo, hi);
    ym = y_free + b0 * usat;
    u = c_u - {P}_COEF_G * b0 * usat;
{update}    if (u_out) *u_out = {prefix}_pi({prefix}_inv_r, {prefix}_inv_w, s->inv, u, 0);
{drive}    if (ym_out) *ym_out = ym;
    return d;
}}
"""
