"""The compiled-solver cache is the user's own (issue 23, A7).

A library in it is loaded with ctypes, i.e. executed: a folder another user
can write (the old fixed folder in the shared temp directory), or a library
another user planted, is refused by name; the cache lives in the user's cache
folder, made 0700, and is bounded. (Tests run as root: other owners are made
with ``os.chown``.)
"""

from __future__ import annotations

import os
import stat
import time

import casadi as ca
import numpy as np
import pytest

from controllers import codegen as codegen_module
from controllers.codegen import CFunction, Codegen, compile_function, default_cache_dir, evict, prepare_cache
from controllers.errors import CodegenCacheError

OTHER_UID = 54321


def tiny() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("twice", [x], [2 * x + 1])


def call(codegen: Codegen, tag: str = "twice") -> np.ndarray:
    fn = CFunction(compile_function(tiny(), tag, codegen), "twice", 2, 2)
    fn.inp[:] = [1.0, 2.0]
    return fn().copy()


def test_the_default_cache_is_in_xdg_cache_home_made_private(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "dock-cosim" / "codegen"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "dock-cosim" / "codegen"
    old = os.umask(0o002)
    try:
        np.testing.assert_array_equal(call(Codegen()), [3.0, 5.0])
    finally:
        os.umask(old)
    for folder in (default_cache_dir(), default_cache_dir().parent):
        assert stat.S_IMODE(os.stat(folder).st_mode) == 0o700, folder
    libraries = list(default_cache_dir().glob("*.so"))
    assert libraries and all(not os.stat(p).st_mode & 0o022 for p in libraries)


def test_a_cache_folder_of_another_user_is_refused(tmp_path):
    folder = tmp_path / "codegen"
    folder.mkdir(mode=0o700)
    os.chown(folder, OTHER_UID, OTHER_UID)
    with pytest.raises(CodegenCacheError, match=rf"{folder} belongs to uid {OTHER_UID}"):
        call(Codegen(cache_dir=folder))


@pytest.mark.parametrize("mode", [0o777, 0o770, 0o1777])
def test_a_cache_folder_others_can_write_is_refused(tmp_path, mode):
    folder = tmp_path / "codegen"
    folder.mkdir()
    os.chmod(folder, mode)
    with pytest.raises(CodegenCacheError, match="writable by others"):
        prepare_cache(folder)


def test_a_symlinked_cache_folder_is_refused(tmp_path):
    (tmp_path / "elsewhere").mkdir(mode=0o700)
    (tmp_path / "codegen").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(CodegenCacheError, match="symlink"):
        prepare_cache(tmp_path / "codegen")


@pytest.mark.parametrize("plant", ["other owner", "group-writable", "symlink"])
def test_a_planted_library_is_never_loaded(tmp_path, plant):
    cache = Codegen(cache_dir=tmp_path / "codegen")
    call(cache)  # the real library, to learn its name
    (library,) = (tmp_path / "codegen").glob("twice_*.so")
    if plant == "other owner":
        os.chown(library, OTHER_UID, OTHER_UID)
    elif plant == "group-writable":
        os.chmod(library, 0o775)
    else:
        real = tmp_path / "planted.so"
        library.rename(real)
        library.symlink_to(real)
    with pytest.raises(CodegenCacheError, match=str(library)):
        call(cache)


def test_the_cache_is_bounded_and_evicts_only_our_oldest_files(tmp_path, monkeypatch):
    folder = prepare_cache(tmp_path / "codegen")
    old = time.time() - 10 * 24 * 3600
    ours = []
    for i in range(4):
        path = folder / f"dual_round_{i:016x}.so"
        path.write_bytes(bytes(1000))
        os.utime(path, (old + i, old + i))
        ours.append(path)
    foreign = folder / "notes.so"
    foreign.write_bytes(bytes(5000))
    os.utime(foreign, (old - 1, old - 1))
    removed = evict(folder, max_bytes=2500)
    assert removed == ours[:2]
    assert foreign.exists() and all(p.exists() for p in ours[2:])
    monkeypatch.setattr(codegen_module, "MAX_CACHE_BYTES", 0)
    monkeypatch.setattr(codegen_module.evict, "__defaults__", (0, ()))
    call(Codegen(cache_dir=folder), tag="fresh")  # a compile evicts the old ones but never what it just made
    assert not any(p.exists() for p in ours) and list(folder.glob("fresh_*.so"))


def test_a_dock_cosim_folder_of_another_user_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    (tmp_path / "dock-cosim" / "codegen").mkdir(parents=True, mode=0o700)
    os.chown(tmp_path / "dock-cosim", OTHER_UID, OTHER_UID)  # it could swap codegen/ for its own
    with pytest.raises(CodegenCacheError, match=rf"dock-cosim belongs to uid {OTHER_UID}"):
        call(Codegen())


def test_one_gcc_run_serves_every_function_of_a_process_that_asks_for_the_same_library(tmp_path, monkeypatch):
    """The agents of one loop ask for the same library before the first compile ends (five gcc runs of one
    source were seen in one test): the second asker shares the first's run."""
    started = []
    popen = codegen_module.subprocess.Popen

    def counting_popen(cmd, *args, **kwargs):
        started.append(cmd[-2])
        return popen(cmd, *args, **kwargs)

    monkeypatch.setattr(codegen_module.subprocess, "Popen", counting_popen)
    codegen = Codegen(cache_dir=tmp_path / "codegen")
    first = CFunction(compile_function(tiny(), "twice", codegen), "twice", 2, 2)
    second = CFunction(compile_function(tiny(), "twice", codegen), "twice", 2, 2)
    for fn in (second, first):  # (the one that asked second waits first)
        fn.inp[:] = [1.0, 2.0]
        np.testing.assert_array_equal(fn(), [3.0, 5.0])
    assert len(started) == 1, started
    assert call(codegen).tolist() == [3.0, 5.0] and len(started) == 1  # installed: later asks load it
