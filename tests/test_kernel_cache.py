"""The compiled kernels' cache is keyed by the source of the files that define kernels only."""

import quadilc._kernel_cache as kc


def test_only_files_that_import_numba_key_the_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(kc, "_PACKAGE", tmp_path)
    kernel, other = tmp_path / "kernel.py", tmp_path / "runner.py"
    kernel.write_text("import numba\n\n@numba.njit\ndef f(x):\n    return x\n")
    other.write_text("# numba's dispatchers are typed once here\n")
    (tmp_path / "sub").mkdir()
    nested = tmp_path / "sub" / "lazy.py"
    nested.write_text("def g():\n    from numba import njit\n    return njit\n")
    first = kc._source_hash()
    other.write_text("# numba's dispatchers are typed once here, the comment edited\n")
    assert kc._source_hash() == first  # a comment that names numba recompiles nothing
    kernel.write_text(kernel.read_text().replace("return x", "return x + 1"))
    assert kc._source_hash() != first
    second = kc._source_hash()
    nested.write_text(nested.read_text() + "\n# edited\n")  # an import inside a function
    assert kc._source_hash() != second
