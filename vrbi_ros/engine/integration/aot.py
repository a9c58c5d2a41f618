"""The compiled kernels ahead of time: one extension module built at install, so that no process
pays Numba's start-up.

:mod:`.kernels` is written for Numba's just-in-time compiler.  Loading its cached machine code
still costs every process about half a second: ``import numba`` (0.2 s) and, at the first kernel
call, the set-up of Numba's compiler context (0.25 s, measured by cProfile in ``vrbi simulate``,
where it counted in ``wall_time_s``).  :func:`main` (``make`` runs it when it sets up ``.venv``:
``VRBI_KERNELS=jit python -c 'from vrbi_ros.engine.integration.aot import main; main()'``) compiles the same functions with ``numba.pycc`` into a plain
extension module, ``_vrbi_kernels_<digest>``, beside the installed packages; :mod:`.kernels`
then imports that (in under a millisecond, without Numba) instead of compiling.  The machine
code is the same LLVM output from the same source, tuned for this CPU (``target_cpu = host``).

The module's name carries a digest of the kernels' source and this module's, numpy's and Python's
versions and the CPU (model and feature flags): after any change to one of them the module no longer matches and
:mod:`.kernels` falls back to Numba's just-in-time compiler (``VRBI_KERNELS=jit`` forces that)
until it is rebuilt.

An ahead-of-time function converts its arguments to the types it was compiled for without
checking them (an int64 array where int32 is expected is read as garbage, or crashes the
process; an integer track coordinate given through the Python API made a coupled run fail
with a "singular" interface matrix).  Each kernel is therefore compiled for exactly the
argument types the engine passes (the types :func:`.kernels.compile_all` calls them with), a
side file lists them, and every call is checked against that list first (:func:`checked`, 0.5
us for a kernel of 4 arrays, about 1 % of a coupled step): a mismatch raises ``TypeError``
naming the kernel and the argument.  ``VRBI_KERNEL_CHECK=0`` switches the check off.

The two settings, ``VRBI_KERNELS`` (``auto``, the default, or ``jit``) and ``VRBI_KERNEL_CHECK``
(``1``, the default, or ``0``), take only those values: another is an error naming the variable.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import sysconfig
import tempfile
from pathlib import Path

PREFIX = "_vrbi_kernels_"
SOURCE = Path(__file__).with_name("kernels.py")


def _cpu() -> str:
    """This CPU's model and feature flags (Linux; the machine type elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            lines = [ln for ln in f if ln.startswith(("model name", "flags", "Features"))]
        return "".join(sorted(set(lines)))
    except OSError:
        return platform.machine()


def digest() -> str:
    """The 16 hex digits naming the module built from this source (the kernels' and this
    module's, which writes the side file) for this interpreter and CPU."""
    import numpy as np
    h = hashlib.sha256(SOURCE.read_bytes() + b"\0" + Path(__file__).read_bytes())
    for part in (np.__version__, sys.version, platform.machine(), _cpu()):
        h.update(b"\0" + part.encode())
    return h.hexdigest()[:16]


def module_name() -> str:
    return PREFIX + digest()


def _spec(t) -> list:
    """[dtype, ndim, layout] of a Numba array type, ["scalar", type] of a scalar one."""
    from numba.core import types
    if isinstance(t, types.Array):
        return [str(t.dtype), int(t.ndim), t.layout]
    return ["scalar", str(t)]


def kernel_names(kernels) -> list[str]:
    """The public kernels of the module ``kernels`` imported with Numba (its dispatchers whose
    names do not start with an underscore; the private ones are helpers they call)."""
    from numba.core.registry import CPUDispatcher
    return sorted(n for n, v in vars(kernels).items() if isinstance(v, CPUDispatcher) and not n.startswith("_"))


def build(out_dir: Path | None = None) -> Path:
    """Compile every public kernel (:func:`kernel_names`) into ``<out_dir>/<module_name()>`` (default: this interpreter's
    site-packages) with the argument types :func:`.kernels.compile_all` calls them with; write
    the side file of those types; remove the modules of other digests.  Returns the module's path.
    The module and its side file are written under temporary names and renamed into place: a
    failed build leaves no half-written module."""
    from numba.pycc import CC

    from . import kernels
    if kernels.BACKEND != "jit":
        raise RuntimeError("the kernels were imported from a built module before the build: run it with VRBI_KERNELS=jit")
    kernels.compile_all()
    out_dir = Path(out_dir or sysconfig.get_paths()["purelib"])
    name = module_name()
    specs = {}
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=".vrbi-kernels-build-") as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        cc.target_cpu = "host"
        cc.verbose = False
        for k in kernel_names(kernels):
            dispatcher = getattr(kernels, k)
            sigs = dispatcher.nopython_signatures
            if len(sigs) != 1:
                raise RuntimeError(f"kernel {k}: compile_all compiled {len(sigs)} signatures, expected exactly one")
            specs[k] = [_spec(t) for t in sigs[0].args]
            cc.export(k, sigs[0])(dispatcher.py_func)
        cc.compile()
        built = [p for p in Path(tmp).iterdir() if p.name.startswith(name) and p.suffix in (".so", ".pyd")]
        if len(built) != 1:
            raise RuntimeError(f"numba.pycc wrote {[p.name for p in Path(tmp).iterdir()]}, expected one module {name}")
        target = out_dir / built[0].name
        side = out_dir / (name + ".json")
        (Path(tmp) / side.name).write_text(json.dumps(specs, indent=1))
        for old in out_dir.glob(PREFIX + "*"):
            if not old.name.startswith(name):
                old.unlink()
        os.replace(Path(tmp) / side.name, side)
        os.replace(built[0], target)
    return target


def setting(name: str, allowed: tuple, default: str) -> str:
    """The environment variable ``name`` (lower case; ``default`` if unset or empty), one of
    ``allowed``: anything else is a ValueError naming the variable (a typo is not ignored)."""
    value = os.environ.get(name, "").strip().lower()
    if not value:
        return default
    if value not in allowed:
        raise ValueError(f"{name}={os.environ[name]!r}: expected one of {', '.join(allowed)}")
    return value


def load():
    """(module, argument specs) of the built module matching this source, or None (also with
    ``VRBI_KERNELS=jit``; ``auto``, the default, takes the module when there is one)."""
    if setting("VRBI_KERNELS", ("auto", "jit"), "auto") == "jit":
        return None
    import importlib
    try:
        name = module_name()                      # (reads kernels.py: absent from a bytecode-only install)
        module = importlib.import_module(name)
    except Exception:                             # noqa: BLE001 - no usable module: Numba's JIT instead
        return None
    side = Path(module.__file__).with_name(name + ".json")
    try:
        specs = json.loads(side.read_text())
    except (OSError, ValueError):
        return None
    if not specs or not all(hasattr(module, k) for k in specs):
        return None
    return module, specs


def checked(name: str, fn, spec: list):
    """``fn`` with its arguments checked against ``spec`` first (arrays: dtype, dimensions and,
    for a C or F layout, contiguity; integer and boolean scalars: their kind): a call that does
    not match raises TypeError naming the kernel and the argument instead of reaching compiled
    code that would read its memory as something else.  The check is one generated function
    per kernel, its tests written out argument by argument (about 0.1 us per array; a loop over
    the specification cost about twice as much)."""
    import numpy as np
    lines, env = [], {"fn": fn, "np": np, "ndarray": np.ndarray}
    for i, s in enumerate(spec):
        a = f"a{i}"
        if s[0] != "scalar":
            env[f"D{i}"] = np.dtype(s[0])
            test = f"type({a}) is ndarray and ({a}.dtype is D{i} or {a}.dtype == D{i}) and {a}.ndim == {int(s[1])}"
            if s[2] in ("C", "F"):
                test += f" and {a}.flags.{s[2].lower()}_contiguous"
            expected = f"{np.dtype(s[0])}, {int(s[1])}-d, {s[2]}"
            lines.append(f"    if not ({test}):\n        raise wrong({i}, {a}, {expected!r})")
        elif "int" in s[1]:
            lines.append(f"    if isinstance({a}, (bool, np.bool_)) or not isinstance({a}, (int, np.integer)):\n"
                         f"        raise wrong({i}, {a}, 'an integer')")
        elif s[1] == "bool":
            lines.append(f"    if not isinstance({a}, (bool, np.bool_)):\n        raise wrong({i}, {a}, 'a bool')")
    args = ", ".join(f"a{i}" for i in range(len(spec)))
    params = ", ".join(f"a{i}=MISSING" for i in range(len(spec))) + ", *extra"
    last = f"a{len(spec) - 1}" if spec else "MISSING"

    def wrong(i, a, expected):
        if isinstance(a, np.ndarray):
            got = f"{a.dtype}, {a.ndim}-d, {'C' if a.flags.c_contiguous else 'F' if a.flags.f_contiguous else 'A'}"
        else:
            got = type(a).__name__
        return TypeError(f"kernel {name}: argument {i} is ({got}), compiled for ({expected})")

    def arity(given):
        count = sum(a is not MISSING for a in given)
        return TypeError(f"kernel {name}: {count} arguments, expected {len(spec)}")

    MISSING = object()
    env.update(wrong=wrong, arity=arity, MISSING=MISSING)
    source = (f"def {name}({params}):\n"
              f"    if extra or {last} is MISSING:\n        raise arity(({args}{',' if spec else ''}) + extra)\n"
              + "".join(ln + "\n" for ln in lines) + f"    return fn({args})\n")
    exec(compile(source, f"<checked kernel {name}>", "exec"), env)
    direct = env[name]
    direct.__doc__ = fn.__doc__
    return direct


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="vrbi_ros.engine.integration.aot", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=None, help="directory for the module (default: site-packages)")
    args = p.parse_args(argv)
    import time
    t0 = time.perf_counter()
    path = build(args.out)
    print(f"compiled kernels: {path} ({time.perf_counter() - t0:.0f} s)")
    return 0
