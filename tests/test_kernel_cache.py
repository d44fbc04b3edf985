"""Numba's cache folder per version of the sources (neurodrone_common.kernel_cache): an edited module
is compiled again, even where only a kernel of another module calls it."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from neurodrone_common import kernel_cache
from neurodrone_common.kernel_cache import (DIGEST_DIGITS, KEEP_VERSIONS, STALE_AFTER_S, KernelCacheError,
                                            kernel_cache_dir, sources_digest)

ROOT = Path(__file__).resolve().parents[1]


def _tree(tmp_path, g_value=1, constant=10):
    """A package ``pkg``: ``a.f`` (cached) calls ``b.g`` and reads ``b.K``, both of another module."""
    pkg = tmp_path / "src" / "pkg"
    pkg.mkdir(parents=True, exist_ok=True)
    (pkg / "__init__.py").write_text("")
    if (pkg / "a.py").exists():  # the caller's file is left as it is (its time stamp too)
        (pkg / "b.py").write_text(_b_source(g_value, constant))
        return tmp_path / "src"
    (pkg / "a.py").write_text(textwrap.dedent("""
        from numba import njit
        from pkg.b import K, g

        @njit(cache=True)
        def f():
            return g() + K
    """))
    (pkg / "b.py").write_text(_b_source(g_value, constant))
    return tmp_path / "src"


def _b_source(g_value, constant):
    return textwrap.dedent(f"""
        from numba import njit
        K = {constant}

        @njit
        def g():
            return {g_value}
    """)


def test_the_digest_follows_every_source_file(tmp_path):
    src = _tree(tmp_path)
    first = sources_digest(src, ("pkg",))
    assert sources_digest(src, ("pkg",)) == first  # the same tree, the same digest
    _tree(tmp_path, g_value=2)
    second = sources_digest(src, ("pkg",))
    assert second != first
    (src / "pkg" / "c.py").write_text("")  # a new, empty module is a new version too
    assert sources_digest(src, ("pkg",)) not in (first, second)
    with pytest.raises(KernelCacheError, match="missing"):
        sources_digest(src, ("pkg", "absent"))


def test_the_folder_is_under_the_project_cache_or_numbas_and_never_nested_twice(tmp_path, monkeypatch):
    src = _tree(tmp_path)
    digest = sources_digest(src, ("pkg",))[:DIGEST_DIGITS]
    monkeypatch.setenv("NEURODRONE_CACHE", str(tmp_path / "project"))
    assert kernel_cache_dir({}, src, ("pkg",)) == tmp_path / "project" / "numba" / digest
    given = {"NUMBA_CACHE_DIR": str(tmp_path / "private")}
    assert kernel_cache_dir(given, src, ("pkg",)) == tmp_path / "private" / digest
    child = {"NUMBA_CACHE_DIR": str(tmp_path / "private" / digest)}  # a child of a configured process
    assert kernel_cache_dir(child, src, ("pkg",)) == tmp_path / "private" / digest


def test_this_process_uses_this_versions_folder():
    folder = kernel_cache.configure()
    assert folder is not None and folder.name == sources_digest()[:DIGEST_DIGITS]
    assert os.environ["NUMBA_CACHE_DIR"] == str(folder)
    import numba

    assert numba.config.CACHE_DIR == str(folder)


def test_old_versions_go_once_stale_and_beyond_the_newest_kept(tmp_path):
    now = time.time()
    names = [f"{k:016x}" for k in range(KEEP_VERSIONS + 3)]
    for age, name in enumerate(names):  # names[0] the newest
        folder = tmp_path / name
        folder.mkdir()
        stamp = now - (0 if age == 0 else STALE_AFTER_S * age)
        os.utime(folder, (stamp, stamp))
    (tmp_path / "not_a_version").mkdir()
    kernel_cache._prune(tmp_path, KEEP_VERSIONS, now=now)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(names[:KEEP_VERSIONS] + ["not_a_version"])


def _run_f(src, env):
    code = "from pkg.a import f; print(f())"
    done = subprocess.run([sys.executable, "-c", code], cwd=src, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return int(done.stdout.strip())


def test_an_edited_callee_runs_its_new_code(tmp_path):
    """Numba's own cache keeps a kernel whose callee (and constant) changed in another module; a
    folder per version of the sources compiles it again."""
    src = _tree(tmp_path)
    plain = dict(os.environ, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(tmp_path / "plain"))

    def versioned():
        folder = kernel_cache_dir({"NUMBA_CACHE_DIR": str(tmp_path / "versions")}, src, ("pkg",))
        return dict(os.environ, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(folder))

    assert _run_f(src, plain) == 11 and _run_f(src, versioned()) == 11
    _tree(tmp_path, g_value=2, constant=20)
    assert _run_f(src, plain) == 11  # Numba's cache alone: the old g and K, silently
    assert _run_f(src, versioned()) == 22
    assert len(list((tmp_path / "versions").iterdir())) == 2
