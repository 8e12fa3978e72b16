"""Finding a libLLVM that Dr.Jit can use."""

from __future__ import annotations

import pytest

from harness import llvm


@pytest.mark.parametrize("name,version", [
    ("/usr/lib/x86_64-linux-gnu/libLLVM-19.so", 19),
    ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", 19),
    ("/usr/lib/llvm-17/lib/libLLVM.so", 17),
    ("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", 15),
    ("/usr/lib/libfoo.so", None),
])
def test_version_from_name(name, version):
    assert llvm.library_major_version(name) == version


def test_explicit_path_wins(tmp_path, monkeypatch):
    lib = tmp_path / "libLLVM-99.so"
    lib.write_bytes(b"")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(lib))
    assert llvm.find_libllvm() == lib


def test_old_versions_are_skipped(tmp_path, monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    (tmp_path / "libLLVM-15.so").write_bytes(b"")
    (tmp_path / "libLLVM-18.so").write_bytes(b"")
    monkeypatch.setattr(llvm, "_SEARCH_GLOBS", (str(tmp_path / "libLLVM-*.so"),))
    assert llvm.find_libllvm().name == "libLLVM-18.so"
    (tmp_path / "libLLVM-18.so").unlink()
    assert llvm.find_libllvm() is None
    path, message = llvm.ensure(install=False)
    assert path is None and "scalar_rgb" in message and "\n" not in message
