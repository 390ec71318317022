"""CasADi functions compiled to C with gcc and called through ctypes.

Shared by the code-generated solver backend and the agents' per-round dual
algebra: :func:`compile_function` generates C for a CasADi ``Function`` and
starts gcc in the background (cached on disk by content hash),
:class:`CFunction` calls the single-input, single-output result with
preallocated buffers (a few microseconds of Python per call), and
:class:`VmFunction` evaluates the same function in CasADi's virtual machine
with the same calling convention, where no compiler is wanted.

The cache (:func:`default_cache_dir`) is the user's own: ``$XDG_CACHE_HOME/dock-cosim/codegen``
(else ``~/.cache/dock-cosim/codegen``), created 0700. A library is loaded
(executed) only if it and its folder belong to this user and nobody else may
write them (:func:`check_private`): a folder in a shared temp directory could
be planted by another user of the machine. The cache is bounded
(:data:`MAX_CACHE_BYTES`): after each compile the least recently used of our own
files go first.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import stat
import subprocess
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.errors import CodegenCacheError

#: The cache's size bound; past it the least recently used generated files are deleted.
MAX_CACHE_BYTES = 1 << 30
#: A file used this recently is never evicted (another process may be about to load it).
EVICT_MIN_AGE_S = 600.0
#: The names this module writes: ``<tag>_<16 hex>.c`` / ``.so`` (and their temp files).
CACHE_FILE = re.compile(r"^[A-Za-z0-9_]+_[0-9a-f]{16}(\.[0-9]+\.[0-9]+\.tmp)?\.(c|so)$")
_COMPILING: dict[Path, tuple[int, subprocess.Popen]] = {}
"""gcc runs not yet installed, by library, with the pid that started them: the agents of one loop often ask
for the same one (a forked child sees its parent's entries and starts its own)."""
_INSTALL_LOCK = threading.Lock()


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/dock-cosim/codegen`` (an absolute ``XDG_CACHE_HOME``), else ``~/.cache/dock-cosim/codegen``."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "dock-cosim" / "codegen"


def check_private(path: Path, what: str) -> None:
    """``path`` (not followed if a symlink) is this user's and neither group- nor world-writable.

    Raises
    ------
    CodegenCacheError
        Naming ``what``, the path and the problem.
    """
    info = os.lstat(path)
    if stat.S_ISLNK(info.st_mode):
        raise CodegenCacheError(f"codegen cache: {what} {path} is a symlink; refusing to use it")
    if info.st_uid != os.geteuid():
        raise CodegenCacheError(f"codegen cache: {what} {path} belongs to uid {info.st_uid}, not to this user "
                                f"(uid {os.geteuid()}); refusing to use it (delete it, or set XDG_CACHE_HOME)")
    if info.st_mode & 0o022:
        raise CodegenCacheError(f"codegen cache: {what} {path} is writable by others (mode {stat.S_IMODE(info.st_mode):o}); "
                                f"refusing to use it (chmod go-w it, or delete it)")


def prepare_cache(folder: Path, check_parent: bool = False) -> Path:
    """The cache ``folder``, created 0700 where missing and checked with :func:`check_private`.

    With ``check_parent`` its parent is checked too (``dock-cosim/`` of the default
    layout: whoever may write the parent may swap the folder).
    """
    folder = Path(folder)
    missing = []
    probe = folder
    while not os.path.lexists(probe) and probe != probe.parent:
        missing.append(probe)
        probe = probe.parent
    for path in reversed(missing):
        try:
            os.mkdir(path, 0o700)
        except FileExistsError:  # (made by another process meanwhile: checked below)
            continue
        except OSError as error:
            raise CodegenCacheError(f"codegen cache: cannot create {path}: {error.strerror} "
                                    "(set XDG_CACHE_HOME to a folder of yours)") from None
        os.chmod(path, 0o700)  # (mkdir's mode passes through the umask)
    if not folder.is_dir():
        raise CodegenCacheError(f"codegen cache: {folder} is not a folder")
    if check_parent:
        check_private(folder.parent, "folder")
    check_private(folder, "folder")
    return folder


def evict(folder: Path, max_bytes: int = MAX_CACHE_BYTES, keep: tuple[Path, ...] = ()) -> list[Path]:
    """Delete the least recently used generated files of this user in ``folder`` until it holds ``max_bytes``.

    Only regular files this module names (:data:`CACHE_FILE`) and this user owns are counted and
    deleted; files used in the last :data:`EVICT_MIN_AGE_S` and ``keep`` stay. Returns what was deleted.
    """
    ours = []
    with os.scandir(folder) as entries:
        for entry in entries:
            if not CACHE_FILE.match(entry.name) or not entry.is_file(follow_symlinks=False):
                continue
            info = entry.stat(follow_symlinks=False)
            if info.st_uid == os.geteuid():
                ours.append((info.st_mtime, info.st_size, Path(entry.path)))
    total = sum(size for _, size, _ in ours)
    removed = []
    now = time.time()
    for mtime, size, path in sorted(ours):
        if total <= max_bytes:
            break
        if path in keep or now - mtime < EVICT_MIN_AGE_S:
            continue
        path.unlink(missing_ok=True)
        total -= size
        removed.append(path)
    return removed


@dataclass(frozen=True)
class Codegen:
    """Where generated C is cached and how gcc compiles it.

    Parameters
    ----------
    cache_dir : Path, optional
        Cache of generated sources and shared libraries, keyed by a hash of the
        source, the CasADi version and the flags (shared by this user's processes:
        writes are atomic). Default :func:`default_cache_dir`, read when compiling.
    cflags : tuple of str
        gcc flags. CasADi's generated helpers (``casadi_sq``, ``casadi_fmax``,
        ``casadi_copy``, ...) are global functions, which ``-fPIC`` makes
        interposable and so never inlined: ``-fno-semantic-interposition``
        lets gcc inline them (what -O3 and that flag gain: ``docs/fast-backend.md``).
    ldflags : tuple of str
        Linker flags after the source (libraries a generated solver calls,
        e.g. FATROP's or HPIPM's from CasADi's own wheel: :meth:`linking`).
    """

    cache_dir: Path | None = None
    cflags: tuple[str, ...] = ("-O3", "-march=native", "-fno-semantic-interposition", "-fno-plt")
    ldflags: tuple[str, ...] = ()

    def linking(self, *libraries: str) -> "Codegen":
        """These settings plus CasADi's headers and the given libraries of CasADi's wheel (``"fatrop"``, ``"hpipm"``, ...).

        Generated code of a CasADi solver plugin calls the solver's own
        library, which the casadi package ships next to its headers.
        """
        root = Path(ca.__file__).parent
        return replace(self, cflags=(*self.cflags, f"-I{root / 'include'}"),
                       ldflags=(*self.ldflags, f"-L{root}", *(f"-l{lib}" for lib in libraries), f"-Wl,-rpath,{root}"))


def compile_function(fun: ca.Function, tag: str, codegen: Codegen):
    """Code-generate ``fun`` to C and start compiling it with gcc (cached by content hash).

    Returns ``(so_path, process)``; ``process`` is None when the library is cached.
    The compiler runs in the background so that the agents of one closed loop
    compile side by side; :class:`CFunction` waits for it at the first call.
    """
    if codegen.cache_dir is None:
        cache = prepare_cache(default_cache_dir(), check_parent=True)
    else:
        cache = prepare_cache(Path(codegen.cache_dir))
    generator = ca.CodeGenerator(f"{tag}.c", {"with_header": False, "verbose": False})
    # CFunction's buffers are plain arrays: a sparse argument would be read compressed.
    sparse = [fun.name_in(i) for i in range(fun.n_in()) if not fun.sparsity_in(i).is_dense()]
    sparse += [fun.name_out(i) for i in range(fun.n_out()) if not fun.sparsity_out(i).is_dense()]
    if sparse:
        raise ValueError(f"codegen: {fun.name()} has sparse arguments {sparse}; densify them")
    generator.add(fun)
    text = generator.dump()
    flags = " ".join(codegen.cflags) + (" | " + " ".join(codegen.ldflags) if codegen.ldflags else "")
    key = hashlib.sha1((text + ca.__version__ + flags).encode()).hexdigest()[:16]
    c_path = cache / f"{tag}_{key}.c"
    so_path = cache / f"{tag}_{key}.so"
    if os.path.lexists(so_path):
        check_private(so_path, "library")
        return so_path, None
    pid, running = _COMPILING.get(so_path, (None, None))
    if pid == os.getpid():  # (started for another agent of this process: one gcc run serves both)
        return so_path, running
    c_tmp = c_path.with_suffix(f".{os.getpid()}.{id(fun)}.tmp.c")
    fd = os.open(c_tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(c_tmp, c_path)  # atomic: another process may be compiling the same source
    tmp = so_path.with_suffix(f".{os.getpid()}.{id(fun)}.tmp.so")
    cmd = ["gcc", *codegen.cflags, "-fPIC", "-shared", "-o", str(tmp), str(c_path), *codegen.ldflags, "-lm"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    proc.dock_tmp = tmp  # type: ignore[attr-defined]
    _COMPILING[so_path] = (os.getpid(), proc)
    return so_path, proc


def wait_compiled(so_path: Path, proc) -> Path:
    """Wait for the gcc run of :func:`compile_function` (if any) and install its library.

    Idempotent: several :class:`CFunction` objects may share one library.
    """
    if proc is None or getattr(proc, "dock_done", False):
        return so_path
    with _INSTALL_LOCK:
        if getattr(proc, "dock_done", False):  # (another thread installed it meanwhile)
            return so_path
        log, _ = proc.communicate()
        _COMPILING.pop(so_path, None)
        if proc.returncode != 0:
            raise RuntimeError(f"codegen: gcc failed for {so_path.name}: {log.decode(errors='replace')[-2000:]}")
        os.chmod(proc.dock_tmp, 0o700)  # (gcc's mode follows the umask, which may leave it group-writable)
        os.replace(proc.dock_tmp, so_path)
        proc.dock_done = True
    evict(so_path.parent, keep=(so_path, so_path.with_suffix(".c")))
    return so_path


class CFunction:
    """Call a generated single-input, single-output CasADi C function through ctypes.

    Preallocated buffers ``inp`` and ``out``: one call costs a few microseconds of Python.
    They may be given, as views into one larger array: one function's output
    is then another's input without a copy.
    """

    def __init__(self, compiled, name: str, n_in: int, n_out: int,
                 inp: np.ndarray | None = None, out: np.ndarray | None = None) -> None:
        self._compiled = compiled
        self._name = name
        self.inp = _buffer(inp, n_in, f"{name} input")
        self.out = _buffer(out, n_out, f"{name} output")
        self._f = None

    def _load(self) -> None:
        so_path = wait_compiled(*self._compiled)
        name = self._name
        check_private(so_path.parent, "folder")
        check_private(so_path, "library")
        try:
            os.utime(so_path)  # used now: the last to be evicted
        except OSError:
            pass
        self._lib = ctypes.CDLL(str(so_path))
        f = getattr(self._lib, name)
        work = getattr(self._lib, f"{name}_work")
        ci = ctypes.c_longlong
        sz = [ci(0) for _ in range(4)]
        work.argtypes = [ctypes.POINTER(ci)] * 4
        work(*[ctypes.byref(x) for x in sz])
        sz_arg, sz_res, sz_iw, sz_w = (max(1, x.value) for x in sz)
        self._iw = (ci * sz_iw)()
        self._w = (ctypes.c_double * sz_w)()
        dp = ctypes.POINTER(ctypes.c_double)
        self._arg = (dp * sz_arg)()
        self._res = (dp * sz_res)()
        self._arg[0] = self.inp.ctypes.data_as(dp)
        self._res[0] = self.out.ctypes.data_as(dp)
        # (no argtypes: the arguments are ctypes objects made once and passed as they are, not Python ints
        # converted through argtypes at every call)
        f.argtypes = None
        f.restype = ctypes.c_int
        self._f = f
        self._args = (*(ctypes.c_void_p(ctypes.addressof(a)) for a in (self._arg, self._res, self._iw, self._w)),
                      ctypes.c_int(0))

    def ready(self) -> None:
        """Wait for the compiler and load the library now (else done at the first call)."""
        if self._f is None:
            self._load()

    def c_handle(self) -> tuple[int, int, int, int, int]:
        """The addresses of the C function and of its work arrays ``(f, arg, res, iw, w)``, for a caller in C.

        Valid while this object lives (it holds the library and the arrays); the
        function reads ``inp`` and writes ``out``.
        """
        self.ready()
        arrays = (self._arg, self._res, self._iw, self._w)
        return (ctypes.cast(self._f, ctypes.c_void_p).value, *(ctypes.addressof(a) for a in arrays))

    def __call__(self) -> np.ndarray:
        if self._f is None:
            self._load()
        if self._f(*self._args) != 0:
            raise RuntimeError("generated function failed")
        return self.out


class VmFunction:
    """Same calling convention as :class:`CFunction`, evaluated by CasADi's virtual machine (no compiler)."""

    def __init__(self, fun: ca.Function, n_in: int, inp: np.ndarray | None = None, out: np.ndarray | None = None) -> None:
        self._fun = fun
        self.inp = _buffer(inp, n_in, f"{fun.name()} input")
        self.out = _buffer(out, fun.size1_out(0), f"{fun.name()} output")

    def ready(self) -> None:
        """Nothing to wait for: the virtual machine needs no compiler."""

    def __call__(self) -> np.ndarray:
        self.out[:] = np.asarray(self._fun(self.inp)).ravel()
        return self.out


def _buffer(given: np.ndarray | None, size: int, what: str) -> np.ndarray:
    """A float64 buffer of ``size``: ``given`` (a contiguous view, checked) or a new one."""
    if given is None:
        return np.zeros(size)
    if given.dtype != np.float64 or given.shape != (size,) or not given.flags.c_contiguous:
        raise ValueError(f"codegen: {what} buffer must be contiguous float64 of shape ({size},), "
                         f"got {given.dtype} {given.shape}")
    return given
