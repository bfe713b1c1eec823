"""The only module that imports CasADi: version check, solver options, numeric ops.

Everything CasADi-specific that other modules need goes through here, so a CasADi
upgrade touches one file.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import casadi as ca
import numpy as np

__all__ = ["ca", "CASADI_VERSION", "SolverInfo", "ipopt_options", "CasadiOps", "solve_nlp", "BufferedFunction",
           "c_compiler", "jit_allowed", "compiled", "compiled_as", "compiled_group"]

CASADI_VERSION = tuple(int(x) for x in ca.__version__.split(".")[:2])
if CASADI_VERSION < (3, 6):  # pragma: no cover - guarded by pyproject
    raise ImportError(f"eapopt needs casadi >= 3.6, found {ca.__version__}")


@dataclass(frozen=True)
class SolverInfo:
    """What every solver result carries: success, status, message, iterations, time."""

    success: bool
    status: str
    message: str
    iterations: int
    time_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def ipopt_options(max_iter: int = 500, tol: float = 1e-10, print_level: int = 0,
                  hessian: str = "exact", **extra: Any) -> dict[str, Any]:
    """Quiet IPOPT options for ``ca.nlpsol``."""
    opts: dict[str, Any] = {
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": tol,
        "ipopt.print_level": int(print_level),
        "ipopt.sb": "yes",
        "print_time": False,
    }
    if hessian != "exact":
        opts["ipopt.hessian_approximation"] = "limited-memory"
    for k, v in extra.items():
        opts[k if "." in k or k in ("expand", "jit") else f"ipopt.{k}"] = v
    return opts


def jit_allowed() -> bool:
    """True when compiled CasADi functions may be used: a C compiler is on PATH and ``$EAPOPT_JIT``
    is not ``0``/``no``/``false``/``off``."""
    if os.environ.get("EAPOPT_JIT", "1").strip().lower() in ("0", "no", "false", "off"):
        return False
    return c_compiler() is not None


def c_compiler() -> str | None:
    """The C compiler CasADi functions are compiled with: ``$CC``, else ``gcc`` or ``cc`` on PATH."""
    for cc in (os.environ.get("CC", "").strip(), "gcc", "cc"):
        if cc and shutil.which(cc):
            return cc
    return None


def compiled(fun: "ca.Function", flags: tuple[str, ...] = ("-O2",)) -> "ca.Function":
    """``fun`` compiled to C, from the on-disk cache (compiled once per machine, not per process).

    The key is a hash of the function's serialisation, the CasADi version, the platform
    (operating system and machine), the compiler and the flags; the shared library lives in ``eapopt._util.cache.cache_dir("casadi")``
    (``$EAPOPT_CACHE_DIR`` overrides it) and is loaded with ``casadi.external``.  The C
    source is generated and compiled in a temporary folder inside the cache, then renamed
    into place, so concurrent processes never see a half-written library and nothing is
    written into the current directory.  A library whose content is not the one its
    compilation recorded (cut short, overwritten) is compiled again, not loaded.

    Raises
    ------
    RuntimeError
        No C compiler, the compiler failed, or the cache folder cannot be made or written
        (the caller falls back to the interpreted function).
    """
    cc = _compiler()
    return _library(fun.name(), (fun.name(),), _digest(cc, flags, fun.serialize()), cc, flags, lambda: (fun,))[0]


def compiled_as(name: str, source: str, key: str, build: Callable[[], "ca.Function"],
                flags: tuple[str, ...] = ("-O2",)) -> "ca.Function":
    """The function ``build()`` would return, compiled to C, cached on disk under ``source`` and ``key``.

    As :func:`compiled`, but the library is found by a digest of the source file that builds the
    function and of ``key`` (with the CasADi version, the platform, the compiler, the flags and this
    module's source) instead of by the function's serialisation, so that a library compiled before is
    loaded without building the function: building and serialising a predictor's symbolic graph
    costs more than loading its library.  When ``source`` cannot be read, the function is built and
    :func:`compiled` keys it by its serialisation.

    Parameters
    ----------
    name : str
        The name of the function ``build`` returns (the symbol inside the library).
    source : str
        The file of the module whose code builds the function (its ``__file__``); every other input
        of the build is in ``key``.
    key : str
        The arguments of the build.
    build : callable
        Returns the ``ca.Function``; called only when the library is not in the cache.
    flags : tuple of str
        The compiler's flags.

    Raises
    ------
    RuntimeError
        No C compiler, the compiler failed, or the cache folder cannot be made or written.
    """
    return compiled_group(name, (name,), source, key, lambda: (build(),), flags)[0]


def compiled_group(library: str, names: tuple[str, ...], source: str, key: str,
                   build: Callable[[], tuple["ca.Function", ...]],
                   flags: tuple[str, ...] = ("-O2",)) -> tuple["ca.Function", ...]:
    """Several functions in one library, as :func:`compiled_as` does one: one compilation for all.

    Parameters
    ----------
    library : str
        The library's name in the cache folder.
    names : tuple of str
        The names of the functions ``build`` returns, in its order.
    source, key, flags
        As for :func:`compiled_as`.
    build : callable
        Returns the functions; called only when the library is not in the cache.

    Returns
    -------
    tuple of casadi.Function
        The compiled functions, in the order of ``names``.

    Raises
    ------
    RuntimeError
        No C compiler, the compiler failed, or the cache folder cannot be made or written.
    """
    cc = _compiler()
    try:
        code = _source_digest(source) + _source_digest(__file__)
    except OSError:
        return tuple(compiled(f, flags) for f in build())
    return _library(library, names, _digest(cc, flags, f"{code}|{library}|{','.join(names)}|{key}"), cc, flags,
                    build)


def _source_digest(path: str) -> str:
    digest = _SOURCE_DIGESTS.get(path)
    if digest is None:
        digest = _SOURCE_DIGESTS[path] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return digest


_SOURCE_DIGESTS: dict[str, str] = {}


def _compiler() -> str:
    cc = c_compiler()
    if cc is None:
        raise RuntimeError("no C compiler on PATH")
    return cc


def _digest(cc: str, flags: tuple[str, ...], what: str) -> str:
    h = hashlib.sha256(f"{ca.__version__}|{sys.platform}|{platform.machine()}|{cc}|{' '.join(flags)}|".encode())
    h.update(what.encode())
    return h.hexdigest()[:24]


def _library(name: str, names: tuple[str, ...], digest: str, cc: str, flags: tuple[str, ...],
             build: Callable[[], tuple["ca.Function", ...]]) -> tuple["ca.Function", ...]:
    """The functions ``names`` of the cached library ``<name>-<digest>.so``, compiled from ``build()`` when it is
    not there yet, or when its content is not the one its build recorded (``<library>.sha256``, written before the
    library: a library cut short or overwritten would crash the process that loads it).  A cache folder that cannot
    be made or written raises RuntimeError, as a failed compilation does."""
    from eapopt._util.cache import cache_dir, prune, touch

    try:
        folder = cache_dir("casadi")
        lib = folder / f"{name}-{digest}.so"
        if _intact(lib):
            touch(lib)
        else:
            _compile(name, names, lib, cc, flags, build)
            prune(folder, keep=(lib,))
    except OSError as e:
        raise RuntimeError(f"compiled {name}: the cache folder cannot be used ({e})") from None
    return tuple(ca.external(n, str(lib)) for n in names)


def _checksum_file(lib: Path) -> Path:
    return lib.with_name(lib.name + ".sha256")


def _intact(lib: Path) -> bool:
    try:
        return _checksum_file(lib).read_text().strip() == hashlib.sha256(lib.read_bytes()).hexdigest()
    except (OSError, UnicodeDecodeError):
        return False


def _compile(name: str, names: tuple[str, ...], lib: Path, cc: str, flags: tuple[str, ...],
             build: Callable[[], tuple["ca.Function", ...]]) -> None:
    funs = tuple(build())
    if tuple(f.name() for f in funs) != tuple(names):
        raise ValueError(f"compiled {name}: built {[f.name() for f in funs]}, expected {list(names)}")
    build_dir = Path(tempfile.mkdtemp(prefix=".build-", dir=lib.parent))
    try:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in funs:
            gen.add(f)
        gen.generate(str(build_dir) + os.sep)
        out = build_dir / f"{name}.so"
        run = subprocess.run([cc, *flags, "-fPIC", "-shared", str(build_dir / f"{name}.c"), "-o", str(out), "-lm"],
                             capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"{cc} failed on {name}.c: {run.stderr.strip()[:200]}")
        check = build_dir / f"{name}.sha256"
        check.write_text(hashlib.sha256(out.read_bytes()).hexdigest())
        os.replace(check, _checksum_file(lib))
        os.replace(out, lib)
    finally:
        shutil.rmtree(build_dir, ignore_errors=True)


_IPOPT_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


def solve_nlp(solver: Any, **args: Any) -> tuple[dict[str, Any], SolverInfo]:
    """Call a CasADi ``nlpsol`` and return (solution dict, :class:`SolverInfo`)."""
    t0 = time.perf_counter()
    sol = solver(**args)
    dt = time.perf_counter() - t0
    st = solver.stats()
    status = str(st.get("return_status", "unknown"))
    success = bool(st.get("success", False)) or status in _IPOPT_OK
    iters = int(st.get("iter_count", st.get("n_call_nlp_f", 0)) or 0)
    return sol, SolverInfo(success, status, status.replace("_", " "), iters, dt)


class BufferedFunction:
    """Evaluate a CasADi ``Function`` on numpy arrays without DM conversions.

    ``Function.buffer()`` binds caller-owned contiguous arrays to the function's inputs
    and outputs once; a call copies the arguments in, evaluates and returns the outputs
    as dense numpy arrays (copies, in the function's shapes).  Converting a large DM
    result to numpy costs as much as evaluating a 5,000-sample loop, so the tuning's
    inner loops (screening, the NLP's value and Jacobian) go through this.

    Every input must be dense; sparse outputs are returned dense.
    """

    def __init__(self, f: "ca.Function"):
        self.f = f
        for i in range(f.n_in()):
            if f.nnz_in(i) != f.numel_in(i):
                raise ValueError(f"BufferedFunction: input {i} of {f.name()} is sparse")
        self._buf, self._eval = f.buffer()
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._out):
            self._buf.set_res(i, memoryview(a))
        self._shape = [f.size_out(i) for i in range(f.n_out())]
        self._dense = [f.nnz_out(i) == f.numel_out(i) for i in range(f.n_out())]
        self._nz = []
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            self._nz.append(None if self._dense[i] else (np.asarray(sp.row(), int), np.asarray(sp.get_col(), int)))

    def rows(self, P: np.ndarray, *rest, out: np.ndarray) -> np.ndarray:
        """The first output for each row of ``P`` as the first input (the other inputs ``rest``
        the same for every row), written into ``out[k]`` (``out``: rows x the output's shape):
        the numbers of ``self(P[k], *rest)[0]``, without copying the inputs ``rest`` and the
        output more than once per row.  Returns ``out``."""
        for a, x in zip(self._in[1:], rest):
            a[:] = np.ravel(np.asarray(x, float), order="F")
        if not self._dense[0]:
            for k, p in enumerate(P):
                out[k] = self(p, *rest)[0]
            return out
        first, res = self._in[0], self._out[0].reshape(self._shape[0][::-1])
        for k, p in enumerate(P):
            first[:] = p
            self._eval()
            if self._buf.ret() != 0:
                raise RuntimeError(f"CasADi function {self.f.name()} failed to evaluate")
            out[k] = res.T
        return out

    def __call__(self, *args) -> list[np.ndarray]:
        for a, x in zip(self._in, args):
            a[:] = np.ravel(np.asarray(x, float), order="F")
        self._eval()
        if self._buf.ret() != 0:
            raise RuntimeError(f"CasADi function {self.f.name()} failed to evaluate")
        out = []
        for o, shape, dense, nz in zip(self._out, self._shape, self._dense, self._nz):
            if dense:
                out.append(o.reshape(shape, order="F").copy())
            else:
                m = np.zeros(shape)
                m[nz[0], nz[1]] = o
                out.append(m)
        return out


class CasadiOps:
    """Elementwise operations on CasADi symbols, with the numpy names control laws use."""

    @staticmethod
    def clip(x, lo, hi):
        return ca.fmin(ca.fmax(x, lo), hi)

    @staticmethod
    def where(cond, a, b):
        return ca.if_else(cond, a, b)

    @staticmethod
    def abs(x):
        return ca.fabs(x)

    @staticmethod
    def sign(x):
        return ca.sign(x)


# --- tuning helpers ---
class SmoothOps:
    """CasADi ops with a smooth saturation: ``clip`` is replaced by

    ``x - sp(x - hi) + sp(lo - x)``,  ``sp(a) = (a + sqrt(a^2 + mu^2)) / 2``,

    which tends to the exact clip as ``mu -> 0`` (the error is at most ``mu/2``).
    ``mu`` may be a number or a CasADi symbol; infinite limits are left out.
    """

    def __init__(self, mu):
        self.mu = mu

    def _sp(self, a):
        return 0.5 * (a + ca.sqrt(a * a + self.mu * self.mu))

    def clip(self, x, lo, hi):
        out = x
        if hi is not None and not (isinstance(hi, float) and hi == float("inf")):
            out = out - self._sp(x - hi)
        if lo is not None and not (isinstance(lo, float) and lo == -float("inf")):
            out = out + self._sp(lo - x)
        return out

    @staticmethod
    def where(cond, a, b):
        return ca.if_else(cond, a, b)


def unit_circle_polyval(coeffs_desc, theta):
    """(Re, Im) of ``sum c_i z^(n-i)`` at ``z = exp(j theta)``; ``coeffs`` numbers or symbols."""
    n = len(coeffs_desc) - 1
    re = 0
    im = 0
    for i, c in enumerate(coeffs_desc):
        p = n - i
        if p == 0:
            re = re + c
        else:
            re = re + c * ca.cos(p * theta)
            im = im + c * ca.sin(p * theta)
    return re, im


def mapaccum_function(step: "ca.Function", n: int, name: str = "sim") -> "ca.Function":
    """``step.mapaccum(name, n)`` (the first input/output is the accumulated state)."""
    return step.mapaccum(name, int(n))
