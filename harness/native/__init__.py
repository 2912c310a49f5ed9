"""The armature-current callback for MuJoCo, built from C on first use.

MuJoCo's ``dcmotor`` actuator integrates the armature current as an exponential
with the wheel speed held and forces ``actearly``; RK4 then passes its averaged
slope through that same update, so the current is first-order accurate only
(``../shared/notes/mujoco4.md``). A ``general`` actuator with ``dyntype="user"``
instead lets MuJoCo integrate the current as an ordinary state, with its rate
given by ``mjcb_act_dyn``. `mujoco.batch.Batch` accepts only C callbacks, so the
rate is a C function (:file:`armature_current.c`), compiled once against the
headers the ``mujoco`` wheel ships (``mujoco/include``) with the system's C
compiler and cached next to the generated model code, keyed by the source and
the MuJoCo version. It reads its parameters from the actuator's ``dynprm``, so
one function serves every model in the process; the callback pointer is
process-global, which is why :func:`install` is called wherever a model with a
user-dynamics actuator is built (every worker process does it itself).

Results are bit-identical whether the callback runs in a batch or a plain loop
and whatever the executor or chunking: the function is pure.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import mujoco

from reduced_model.codegen import cache_dir

__all__ = ["NativeBuildError", "install", "library_path", "SOURCE"]

SOURCE = Path(__file__).with_name("armature_current.c")
SYMBOL = "armature_current_dot"
_ACT_DYN = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int)
_installed = None   # (library, function pointer): kept alive while installed


class NativeBuildError(RuntimeError):
    """The callback could not be built or loaded; the message says why and what to do."""


def _include_dir() -> Path:
    return Path(mujoco.__file__).resolve().parent / "include"


def library_path() -> Path:
    """Where the compiled callback lives (it may not exist yet)."""
    key = hashlib.sha256(SOURCE.read_bytes() + mujoco.__version__.encode()
                         + sys.platform.encode()).hexdigest()[:16]
    return cache_dir() / f"armature_current-{key}.so"


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _build(target: Path) -> None:
    cc = _compiler()
    if cc is None:
        raise NativeBuildError(
            "the accurate MuJoCo plant (--plant rk4-current) needs a C compiler to build its "
            "armature-current callback once, and none was found (tried $CC, cc, gcc, clang); "
            "install one (Debian: apt-get install gcc) or use --plant dcmotor-euler")
    include = _include_dir()
    if not (include / "mujoco" / "mujoco.h").exists():
        raise NativeBuildError(f"MuJoCo's C headers are missing under {include}; reinstall "
                               "the mujoco wheel, or use --plant dcmotor-euler")
    target.parent.mkdir(parents=True, exist_ok=True)
    print("harness: building the armature-current callback for MuJoCo (one time)...",
          file=sys.stderr, flush=True)
    # Compile to a temporary name and rename: two processes building at once both succeed.
    fd, tmp = tempfile.mkstemp(dir=target.parent, suffix=".so.tmp")
    os.close(fd)
    cmd = [cc, "-O2", "-shared", "-fPIC", "-std=c99", f"-I{include}", str(SOURCE), "-o", tmp]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise NativeBuildError(f"building the armature-current callback failed "
                               f"({' '.join(cmd)}):\n{proc.stderr.strip()}")
    os.replace(tmp, target)


def install() -> None:
    """Build (once per machine) and load the callback (once per process), and set it as
    ``mjcb_act_dyn`` (each time: a caller such as the Python API may have restored the
    process's previous callback since)."""
    global _installed
    if _installed is not None:
        mujoco.set_mjcb_act_dyn(_installed[1])
        return
    path = library_path()
    if not path.exists():
        _build(path)
    try:
        lib = ctypes.CDLL(str(path))
        func = _ACT_DYN((SYMBOL, lib))
    except (OSError, AttributeError) as exc:
        raise NativeBuildError(f"cannot load the armature-current callback {path}: {exc}; "
                               "delete the file to rebuild it") from None
    mujoco.set_mjcb_act_dyn(func)
    _installed = (lib, func)
