"""Compile CasADi functions to C in the background and cache the shared library on disk.

The cache key is the SHA-256 of the generated C source, so a changed model or robot gives a
new library and an unchanged one loads in milliseconds. A missing library is compiled by a
background ``gcc`` process while the caller keeps using the interpreted CasADi functions
(same results, about 5x slower); :meth:`Compilation.poll` swaps the compiled ones in when the
build is done. Without a C compiler, or with ``TACTER_CODEGEN=0``, nothing is compiled.

Cache directory: ``$TACTER_CACHE_DIR/casadi`` (default ``~/.cache/tacter/casadi``).
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from tacter_ctrl.fileio import atomic_output
from tacter_ctrl.fileio import cache_dir as _cache_dir

log = logging.getLogger(__name__)

#: -O1 compiles the large derivative code about twice as fast as -O2 for the same run time.
_COMPILER_FLAGS = ["-O1", "-fPIC", "-shared"]


def cache_dir() -> Path:
    """Directory holding compiled model libraries (:func:`tacter_ctrl.fileio.cache_dir`)."""
    return _cache_dir("casadi")


def compiler() -> str | None:
    """Path of the C compiler to use, or None (codegen disabled or no compiler)."""
    if os.environ.get("TACTER_CODEGEN", "1") == "0":
        return None
    for name in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


class Compilation:
    """A library being built (or already cached) for a set of functions."""

    def __init__(self, funcs: dict[str, ca.Function], cc: str):
        self.names = {k: f.name() for k, f in funcs.items()}
        self._tmp = Path(tempfile.mkdtemp(prefix="tacter_cg_"))
        gen = ca.CodeGenerator("tact_model.c", {"with_header": False})
        for f in funcs.values():
            gen.add(f)
        gen.generate(str(self._tmp) + os.sep)
        src = self._tmp / "tact_model.c"
        key = hashlib.sha256(src.read_bytes() + " ".join(_COMPILER_FLAGS).encode()).hexdigest()
        self.library = cache_dir() / f"tact_{key[:24]}.so"
        self._proc: subprocess.Popen | None = None
        self.failed = False
        if not self.library.is_file():
            self._part = self._tmp / "lib.so"
            try:
                self._stderr = open(self._tmp / "cc.log", "wb")
                self._proc = subprocess.Popen(
                    [cc, *_COMPILER_FLAGS, str(src), "-o", str(self._part), "-lm"],
                    stdout=subprocess.DEVNULL, stderr=self._stderr)
            except OSError as exc:
                log.warning("model code not compiled (%s): the interpreted functions serve", exc)
                self.failed = True

    def poll(self, wait: bool = False) -> dict[str, ca.Function] | None:
        """The compiled functions once the library exists, else None (``wait``: block)."""
        if self.failed:
            return None
        if self._proc is not None:
            if wait:
                self._proc.wait()
            if self._proc.poll() is None:
                return None
            ok = self._proc.returncode == 0
            code = self._proc.returncode
            self._proc = None
            self._stderr.close()
            if not ok:
                err = (self._tmp / "cc.log").read_text(errors="replace").strip()
                log.warning("compiling the model code failed (exit %s); the interpreted "
                            "functions serve. Compiler said: %s", code, err[-2000:] or "nothing")
                self.failed = True
                return None
            try:
                with atomic_output(self.library, durable=False) as tmp:  # never half a library
                    shutil.copyfile(self._part, tmp)
            except OSError as exc:
                log.warning("compiled model code not cached at %s (%s)", self.library, exc)
                self.failed = True
                return None
        shutil.rmtree(self._tmp, ignore_errors=True)
        try:
            return {k: ca.external(name, str(self.library)) for k, name in self.names.items()}
        except RuntimeError:
            self.failed = True
            return None


def start(funcs: dict[str, ca.Function]) -> Compilation | None:
    """Begin compiling ``funcs`` (or find them cached); None when codegen is off."""
    cc = compiler()
    if cc is None:
        return None
    return Compilation(funcs, cc)
