"""C code generation for the MPC's NLP functions, compiled once and cached on disk.

CasADi evaluates the NLP's functions (cost and constraints, their derivatives, the Hessian of
the Lagrangian) in its virtual machine; the same functions generated as C and compiled with
``-O1`` evaluate about four times faster (the Hessian of the horizon-20 problem, 139 k
instructions: 0.75 ms in the virtual machine, 0.16 ms compiled, measured on one core).
Compiling that much code takes tens of seconds, so the library is kept in a cache directory
under a hash of the generated source, the CasADi version, the compiler and its flags: the
same problem is compiled once per machine, a changed weight or horizon is a new problem.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import casadi as ca


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/iauv_toolbox/mpc``, or ``~/.cache/iauv_toolbox/mpc``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "iauv_toolbox" / "mpc"


def compiled_library(
    functions: Sequence[ca.Function],
    cache_dir: Path,
    compiler: str = "gcc",
    flags: Sequence[str] = ("-O1",),
) -> Path:
    """Shared library holding ``functions`` (by their names), compiled unless already cached.

    Parameters
    ----------
    functions : sequence of casadi.Function
        Functions to generate; each is exported under its own name.
    cache_dir : Path
        Where libraries are kept (created if missing).
    compiler : str
        C compiler command.
    flags : sequence of str
        Compiler flags (``-shared -fPIC`` are added).

    Returns
    -------
    Path
        The library, ``cache_dir / "mpc_<hash>.so"``.

    Raises
    ------
    RuntimeError
        The compiler is missing or fails (its error output is in the message).
    """
    cg = ca.CodeGenerator("iauv_mpc.c", {"with_header": False})
    for f in functions:
        cg.add(f)
    source = cg.dump()
    stamp = [source, str(ca.CasadiMeta.version()), compiler, *flags]  # what the library needs
    key = hashlib.sha256("\0".join(stamp).encode()).hexdigest()[:20]
    cache_dir.mkdir(parents=True, exist_ok=True)
    lib = cache_dir / f"mpc_{key}.so"
    if lib.exists():
        return lib
    # build under temporary names, then rename: concurrent builders never see a partial file
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        src, out = Path(tmp) / "iauv_mpc.c", Path(tmp) / "iauv_mpc.so"
        src.write_text(source)
        cmd = [compiler, *flags, "-shared", "-fPIC", str(src), "-o", str(out)]
        try:
            subprocess.run(cmd, check=True, capture_output=True, text=True)
        except FileNotFoundError as err:
            raise RuntimeError(f"MPC code generation: compiler {compiler!r} not found") from err
        except subprocess.CalledProcessError as err:
            raise RuntimeError(
                f"MPC code generation: {' '.join(cmd)} failed:\n{err.stderr[-2000:]}"
            ) from err
        os.replace(out, lib)
    return lib
