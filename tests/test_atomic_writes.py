"""Every writer survives being killed mid-write: the target is the previous complete file.

Each public writer first writes its target once (version 1). A child process
(``sys.executable -c``) then writes version 2 with the underlying write function patched so
that it writes part of the file, touches a marker and blocks; the parent waits for the marker
and sends SIGKILL. The target must still be byte-identical to version 1 and open; the partial
file is a ``.NAME.*.tmp`` beside it, and the next write (version 3) succeeds with it lying
there. All children run at once (one module fixture), so the file takes a few seconds.
"""

import builtins
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

HERE = Path(__file__).resolve().parent
BUILTIN_CRUSHING = HERE.parent / "multiscale/data/recordings/peppercorn/crushing.csv"


# -- the writers, each writing a file that depends on ``version`` ---------------------------

def _dataset(version: int) -> xr.Dataset:
    return xr.Dataset({"force": ("test", np.arange(2000.0) * version, {"units": "N"})},
                      attrs={"version": version})


def _archive(path, version):
    from multiscale.archive import write_archive

    write_archive({"fits/strength": _dataset(version), "dem/bed_0": _dataset(version + 10)},
                  path, {"version": version, "note": "x" * 1000})


def _dataset_writer(path, version):
    from multiscale.archive import write_dataset

    write_dataset(_dataset(version), path)


def _recordings_csv(path, version):
    from multiscale.recordings import read_crushing, write_csv

    ds = read_crushing(BUILTIN_CRUSHING)
    ds.attrs["comments"] = f"version {version}"
    write_csv(ds, path)


def _recordings_netcdf(path, version):
    from multiscale.recordings import write_netcdf

    write_netcdf(_dataset(version), path)


def _dem_netcdf(path, version):
    from dem.results import write_netcdf

    write_netcdf(_dataset(version), path)


def _dem_vtp(path, version):
    from dem.particles import Particles
    from dem.results import write_vtp

    rng = np.random.default_rng(version)
    p = Particles(400)
    p.add(rng.uniform(0, 0.04, (400, 3)), np.full(400, 0.002 * version), density=1200.0)
    write_vtp(p, path)


def _pbm_netcdf(path, version):
    from pbm.results import write_netcdf

    write_netcdf(_dataset(version), path)


def _figure(path, version):
    import matplotlib.pyplot as plt

    from multiscale.figures import save

    fig, ax = plt.subplots()
    ax.plot(np.arange(50) * version)
    save(fig, path)


#: name -> (writer, file name, the low-level write the child makes block)
WRITERS = {
    "archive.write_archive": (_archive, "run.nc", "datatree"),
    "archive.write_dataset": (_dataset_writer, "fits.nc", "netcdf"),
    "recordings.write_csv": (_recordings_csv, "crushing.csv", "open"),
    "recordings.write_netcdf": (_recordings_netcdf, "recording.nc", "netcdf"),
    "dem.results.write_netcdf": (_dem_netcdf, "dem.nc", "netcdf"),
    "dem.results.write_vtp": (_dem_vtp, "compressed.vtp", "text"),
    "pbm.results.write_netcdf": (_pbm_netcdf, "pbm.nc", "netcdf"),
    "figures.save": (_figure, "fig.png", "savefig"),
}


def _check_opens(name: str, path: Path) -> None:
    """The file is complete in its format (xarray, the recordings reader, XML, PNG)."""
    if path.suffix == ".nc":
        if name == "archive.write_archive":
            from multiscale.archive import read_archive

            groups, attrs = read_archive(path)
            assert set(groups) == {"fits/strength", "dem/bed_0"}
        else:
            with xr.open_dataset(path) as ds:
                ds.load()
                assert ds["force"].size == 2000
    elif path.suffix == ".csv":
        from multiscale.recordings import read_crushing

        assert read_crushing(path)["crushing_force"].size > 3
    elif path.suffix == ".vtp":
        assert ET.parse(path).getroot().tag == "VTKFile"
    else:
        import matplotlib.image

        assert matplotlib.image.imread(path).ndim == 3


# -- the child: patch the low-level write so that it stops half way and blocks --------------

def _block(path, marker) -> None:
    path = Path(path)
    data = path.read_bytes()
    with builtins.open(path, "wb") as fh:  # half of the file, as a killed writer leaves it
        fh.write(data[: len(data) // 2])
    Path(marker).touch()
    time.sleep(120)


def _patch_blocking(kind: str, marker: str) -> None:
    """Make the ``kind`` of low-level write stop half way and block (in this process)."""

    def after(orig, which):
        def wrapper(self, target=None, *args, **kwargs):
            out = orig(self, target, *args, **kwargs)
            _block(self if which == "self" else target, marker)
            return out
        return wrapper

    if kind == "netcdf":
        xr.Dataset.to_netcdf = after(xr.Dataset.to_netcdf, "target")
    elif kind == "datatree":
        xr.DataTree.to_netcdf = after(xr.DataTree.to_netcdf, "target")
    elif kind == "savefig":
        import matplotlib.figure

        matplotlib.figure.Figure.savefig = after(matplotlib.figure.Figure.savefig, "target")
    elif kind == "text":
        import pathlib

        pathlib.Path.write_text = after(pathlib.Path.write_text, "self")
    else:
        _patch_open(marker)


def _patch_open(marker: str) -> None:
    import multiscale.recording_files  # where write_csv opens its file

    class _BlockOnClose:
        def __init__(self, fh, path):
            self.fh, self.path = fh, path

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()
            _block(self.path, marker)

        def write(self, text):
            return self.fh.write(text)

    def blocking_open(file, mode="r", *args, **kwargs):
        fh = builtins.open(file, mode, *args, **kwargs)
        return _BlockOnClose(fh, file) if "w" in mode else fh

    multiscale.recording_files.open = blocking_open  # shadows the builtin in that module only


def _child(name: str, target: str, marker: str) -> None:
    write, _, kind = WRITERS[name]
    _patch_blocking(kind, marker)
    write(Path(target), 2)
    print("the patched writer returned instead of blocking", file=sys.stderr)
    sys.exit(3)


CHILD = (f"import sys; sys.path.insert(0, {os.fspath(HERE)!r}); import test_atomic_writes as t; "
         "t._child(*sys.argv[1:4])")


def _leftovers(path: Path) -> list[Path]:
    return sorted(path.parent.glob(f".{path.name}.*.tmp"))


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """Per writer: (target, version-1 bytes), after a child writing version 2 was killed."""
    root = tmp_path_factory.mktemp("killed")
    state, children = {}, {}
    for k, (name, (write, filename, _)) in enumerate(WRITERS.items()):
        folder = root / f"w{k}"
        folder.mkdir()
        target = folder / filename
        write(target, 1)
        state[name] = (target, target.read_bytes())
        marker = folder / "marker"
        env = dict(os.environ, MPLBACKEND="Agg")
        children[name] = (marker, subprocess.Popen(
            [sys.executable, "-c", CHILD, name, os.fspath(target), os.fspath(marker)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env))
    deadline = time.monotonic() + 120
    failures = {}
    for name, (marker, proc) in children.items():
        while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        blocked = marker.exists()
        proc.send_signal(signal.SIGKILL)
        _, err = proc.communicate()
        if not blocked:
            failures[name] = err.decode(errors="replace")[-2000:]
        else:
            assert proc.returncode == -signal.SIGKILL
    return state, failures


@pytest.mark.parametrize("name", list(WRITERS))
def test_killed_writer_leaves_the_previous_complete_file(killed, name):
    state, failures = killed
    assert name not in failures, failures.get(name)
    target, before = state[name]
    assert target.read_bytes() == before  # byte-identical to the previous complete file
    _check_opens(name, target)
    partial = _leftovers(target)
    assert len(partial) == 1, partial  # the killed write went to a temporary name beside it
    assert partial[0].read_bytes() != before


@pytest.mark.parametrize("name", list(WRITERS))
def test_next_write_after_a_kill_succeeds(killed, name):
    state, failures = killed
    assert name not in failures, failures.get(name)
    target, before = state[name]
    stale = _leftovers(target)
    WRITERS[name][0](target, 3)
    assert target.read_bytes() != before
    _check_opens(name, target)
    assert _leftovers(target) == stale  # the stale one is neither reused nor multiplied
    umask = os.umask(0o022)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_stale_temporaries_do_not_break_writing_or_reading(tmp_path):
    from multiscale.archive import read_archive, read_dataset, write_dataset

    target = tmp_path / "run.nc"
    for k in range(5):
        (tmp_path / f".run.nc.{k:08d}.tmp").write_bytes(b"\x89HDF garbage" * k)
    (tmp_path / ".run.nc.dir.tmp").mkdir()
    write_dataset(_dataset(4), target)
    assert float(read_dataset(target)["force"][1]) == 4.0
    _archive(target, 5)
    groups, attrs = read_archive(target)
    assert attrs["version"] == 5 and float(groups["fits/strength"]["force"][1]) == 5.0
    assert len(_leftovers(target)) == 6


def _helpers():
    from dem.results import atomic_write as dem_atomic
    from multiscale.archive import atomic_write
    from pbm.results import _atomic_write as pbm_atomic

    return {"multiscale": atomic_write, "dem": dem_atomic, "pbm": pbm_atomic}


@pytest.mark.parametrize("which", ["multiscale", "dem", "pbm"])
@pytest.mark.parametrize("exc", [KeyboardInterrupt, OSError, ValueError])
def test_interrupted_write_removes_its_temporary(tmp_path, which, exc):
    atomic = _helpers()[which]
    target = tmp_path / "sub" / "out.bin"
    atomic(target, lambda tmp: tmp.write_bytes(b"complete"))
    seen = []

    def write(tmp):
        seen.append(tmp)
        assert tmp.parent == target.parent and tmp.name.startswith(".out.bin.")
        assert tmp.name.endswith(".tmp")
        tmp.write_bytes(b"partial")
        raise exc("stop")

    with pytest.raises(exc):
        atomic(target, write)
    assert target.read_bytes() == b"complete"
    assert not seen[0].exists() and _leftovers(target) == []
