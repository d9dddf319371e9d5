"""CasADi functions compiled to C shared libraries, cached on disk, for the hot per-point evaluations.

CasADi's SX virtual machine interprets one instruction at a time; the same function as generated C
compiled by the system's C compiler evaluates several times faster. A library is named by a hash of its
serialization, the compiler flags, the compiler and CasADi's version, so the same model finds its library in
the cache on the next solve. It is written to a temporary file and renamed into place under a lock file: a
process needing a library that another one is compiling waits for it instead of compiling it again. Without
a compiler, when a compile fails or with ``MRS_COMPILE=0``, the original function is returned: compiling
only ever changes speed, never values.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import IO, Sequence

import casadi as ca

from . import phases

try:
    import fcntl
except ImportError:  # not POSIX
    fcntl = None  # type: ignore[assignment]

#: ``MRS_COMPILE=0`` turns compiling off (the default is on where a C compiler exists).
SWITCH_ENV = "MRS_COMPILE"
#: Where compiled libraries are kept (default ``~/.cache/mrs/compiled``).
CACHE_ENV = "MRS_COMPILE_CACHE"
#: -O1: several times faster than -O0 code; -O2/-O3 compile up to twice as long for no faster code here. No fused
#: multiply-adds (where the target has them), so the compiled values are the interpreter's to the last bit.
FLAGS = ("-O1", "-ffp-contract=off", "-shared", "-fPIC")
#: A compile that takes longer than this is given up (the function stays interpreted).
COMPILE_TIMEOUT = 300.0


@dataclass
class CompileCounts:
    """How often this process compiled, loaded from the cache and fell back (for tests and diagnostics)."""

    compiled: int = 0
    loaded: int = 0
    fallbacks: int = 0


counts = CompileCounts()


def compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` (may carry flags) or ``cc`` on the PATH; None when there is none."""
    command = shlex.split(os.environ.get("CC", "")) or ["cc"]
    found = shutil.which(command[0])
    return [found, *command[1:]] if found else None


def enabled() -> bool:
    """Whether compiling is on: not switched off by ``MRS_COMPILE=0`` and a compiler exists."""
    return os.environ.get(SWITCH_ENV, "1").strip() != "0" and compiler() is not None


def cache_dir() -> Path:
    """The cache directory (``$MRS_COMPILE_CACHE`` or ``~/.cache/mrs/compiled``)."""
    configured = os.environ.get(CACHE_ENV)
    return Path(configured).expanduser() if configured else Path.home() / ".cache" / "mrs" / "compiled"


@lru_cache(maxsize=8)
def _compiler_identity(command: tuple[str, ...]) -> str:
    """The compiler's ``--version`` text: a library built by another compiler is another cache entry."""
    try:
        done = subprocess.run([*command, "--version"], capture_output=True, text=True, timeout=30)
        return " ".join(command) + "\n" + done.stdout
    except (OSError, subprocess.SubprocessError):
        return " ".join(command)


def source_of(function: ca.Function) -> str:
    """The function's generated C source (its exported symbol is the function's name)."""
    generator = ca.CodeGenerator(function.name())
    generator.add(function)
    return generator.dump()


def library_path(function: ca.Function | None, command: Sequence[str], key: str | None = None) -> Path:
    """Where the library of ``function`` built by ``command`` with :data:`FLAGS` is cached.

    The key is the function's serialization (what its generated C is made from, and a third of the time to
    generate it), or ``key`` when the caller has one that determines the function (what it is made from), the flags,
    the compiler and CasADi's version: a cached library costs no code generation.
    """
    text = key if key is not None else function.serialize()
    key = "\0".join([text, " ".join(FLAGS), _compiler_identity(tuple(command)), ca.__version__])
    return cache_dir() / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.so"


def _start_compile(source: str, target: Path, command: Sequence[str]) -> tuple[subprocess.Popen, Path, Path]:
    """Write the source beside the target and start the compiler on it, into a temporary library."""
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, c_file = tempfile.mkstemp(prefix=target.stem + ".", suffix=".c", dir=target.parent)
    with os.fdopen(handle, "w") as stream:
        stream.write(source)
    output = Path(c_file).with_suffix(".so.tmp")
    process = subprocess.Popen([*command, *FLAGS, c_file, "-o", str(output), "-lm"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return process, Path(c_file), output


def _finish_compile(process: subprocess.Popen, c_file: Path, output: Path, target: Path) -> bool:
    """Wait for a compile; on success move its library into place atomically. True when it is there."""
    try:
        process.communicate(timeout=COMPILE_TIMEOUT)
        ok = process.returncode == 0 and output.exists()
        if ok:
            os.replace(output, target)
        return ok
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        return False
    finally:
        for leftover in (c_file, output):
            leftover.unlink(missing_ok=True)


def _load(name: str, path: Path) -> ca.Function | None:
    try:
        return ca.external(name, str(path))
    except RuntimeError:
        return None


def _lock(target: Path, block: bool) -> IO[str] | None:
    """The target's lock file, held exclusively while it is compiled; None when another process holds it and not
    ``block``. Where ``fcntl`` is missing (not POSIX) there is no lock: two processes may then compile the same."""
    target.parent.mkdir(parents=True, exist_ok=True)
    stream = open(target.with_suffix(".lock"), "a")
    if fcntl is None:
        return stream
    try:
        fcntl.flock(stream, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        return stream
    except BlockingIOError:
        stream.close()
        return None


def _fill(functions: Sequence[ca.Function], paths: list[Path], result: list[ca.Function | None],
          command: Sequence[str], indices: list[int], block: bool) -> list[int]:
    """Compile the ``indices`` missing from the cache, all at once, each under its lock; a library another process
    compiled meanwhile is loaded instead. Returns the indices another process is compiling (only when not ``block``)."""
    busy, pending = [], []
    try:
        for i in indices:
            lock = _lock(paths[i], block)
            if lock is None:
                busy.append(i)
                continue
            result[i] = _load(functions[i].name(), paths[i]) if paths[i].exists() else None
            if result[i] is not None:
                counts.loaded += 1
                lock.close()
                continue
            try:
                pending.append((i, lock, *_start_compile(source_of(functions[i]), paths[i], command)))
            except (RuntimeError, OSError):
                lock.close()
    except OSError:  # the cache directory or a lock file cannot be made: nothing more is compiled
        pass
    for i, lock, process, c_file, output in pending:
        with lock:
            if _finish_compile(process, c_file, output, paths[i]):
                result[i] = _load(functions[i].name(), paths[i])
                counts.compiled += result[i] is not None
    return busy


def cached(names: Sequence[str], keys: Sequence[str]) -> list[ca.Function] | None:
    """The compiled functions ``names`` whose libraries are cached under ``keys`` (see :func:`library_path`), when
    all of them are there and load; else None. Nothing is built, compiled or waited for."""
    command = compiler()
    if not enabled() or command is None:
        return None
    try:
        paths = [library_path(None, command, key) for key in keys]
    except OSError:
        return None
    if not all(path.exists() for path in paths):
        return None
    loaded = [_load(name, path) for name, path in zip(names, paths)]
    if any(f is None for f in loaded):
        return None
    counts.loaded += len(loaded)
    return loaded  # type: ignore[return-value]


def compiled(functions: Sequence[ca.Function], keys: Sequence[str] | None = None,
             compile_missing: bool = True) -> list[ca.Function]:
    """Each function as a compiled external one where possible, else the function itself.

    Libraries in the cache are loaded; missing ones are compiled (all at once, one compiler process each);
    one that another process is compiling is waited for. ``keys`` (one per function) replace the functions'
    serializations in the cache key (:func:`library_path`). Without ``compile_missing`` only cached libraries are
    used (a missing one leaves its function interpreted). Nothing here raises on a missing or failing compiler: the
    caller always gets functions with the same values.
    """
    command = compiler()
    if not functions or not enabled() or command is None:
        return list(functions)
    try:
        paths = [library_path(f, command, k) for f, k in zip(functions, keys or [None] * len(functions))]
    except (RuntimeError, OSError):
        counts.fallbacks += len(functions)
        return list(functions)
    result: list[ca.Function | None] = [_load(f.name(), p) if p.exists() else None
                                        for f, p in zip(functions, paths)]
    counts.loaded += sum(r is not None for r in result)
    if not compile_missing:
        return [r if r is not None else f for r, f in zip(result, functions)]
    missing = [i for i, r in enumerate(result) if r is None]
    if missing:
        phases.announce(f"compiling {len(missing)} point function(s) of this model to C: its first solve only, "
                        "later ones load them from the cache")
    busy = _fill(functions, paths, result, command, missing, block=False)
    if busy:
        phases.announce(f"waiting for another solve compiling {len(busy)} point function(s) of this model")
    _fill(functions, paths, result, command, busy, block=True)
    counts.fallbacks += sum(r is None for r in result)
    return [r if r is not None else f for r, f in zip(result, functions)]
