"""The engine's stale-cache check drops only kernels that inline other files' kernels."""

from dem import _jit


def test_stale_linked_kernels_are_dropped_and_others_kept(tmp_path):
    linked = tmp_path / "kernel._advance-231.py311.nbi"
    alone = tmp_path / "fragmentation._place-70.py311.nbi"
    for f in (linked, alone, tmp_path / "kernel._advance-231.py311.1.nbc"):
        f.write_bytes(b"x")
    (tmp_path / "numba_sources.sha256").write_text("an old stamp")
    _jit._invalidate_stale_cache(tmp_path)
    assert not linked.exists() and not (tmp_path / "kernel._advance-231.py311.1.nbc").exists()
    assert alone.exists()
    assert (tmp_path / "numba_sources.sha256").read_text() == _jit._stamp_text()
    linked.write_bytes(b"x")  # a fresh compile under the current stamp survives
    _jit._invalidate_stale_cache(tmp_path)
    assert linked.exists()


def test_the_stamp_covers_only_the_linked_sources():
    assert set(_jit.LINKED_SOURCES) >= {"kernel.py", "contact.py", "grid.py", "walls.py"}
    assert "fragmentation.py" not in _jit.LINKED_SOURCES and "energy.py" not in \
        _jit.LINKED_SOURCES
