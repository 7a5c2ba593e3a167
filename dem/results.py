"""Results as xarray Datasets (units and long_name on every variable), netCDF and VTK output."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

TIME_SERIES = {
    "platen_displacement": ("m", "platen travel since the start of compression"),
    "platen_force": ("N", "force of the particles on the platen (upward positive), mean over "
                          "the steps since the previous output"),
    "platen_force_instant": ("N", "force of the particles on the platen at the output step"),
    "base_force": ("N", "force of the particles on the base (downward positive), mean over the "
                        "steps since the previous output"),
    "kinetic_energy": ("J", "translational plus rotational kinetic energy of all particles"),
    "n_particles": ("1", "number of particles"),
    "n_broken": ("1", "number of break events so far (one per broken particle, fragments "
                      "included)"),
    "fines_mass": ("kg", "mass in the fines reservoir (below the smallest simulated size)"),
}


def _attr_value(v):
    if isinstance(v, bool):
        return int(v)
    if v is None:
        return "none"
    if isinstance(v, (int, float, str, np.integer, np.floating)):
        return v
    return str(v)


def particle_dataset_vars(particles) -> dict:
    """Final particle state on dim ``particle``: (dims, values, attrs) tuples."""
    n = particles.n
    x = particles.x[:n]
    return {
        "particle_id": (("particle",), particles.id[:n].copy(),
                        {"units": "1", "long_name": "unique particle id"}),
        "diameter": (("particle",), 2.0 * particles.radius[:n],
                     {"units": "m", "long_name": "particle diameter"}),
        "mass": (("particle",), particles.mass[:n].copy(),
                 {"units": "kg", "long_name": "particle mass"}),
        "position": (("particle", "xyz"), x.copy(),
                     {"units": "m", "long_name": "particle centre position"}),
        "velocity": (("particle", "xyz"), particles.v[:n].copy(),
                     {"units": "m s-1", "long_name": "particle velocity"}),
        "generation": (("particle",), particles.generation[:n].copy(),
                       {"units": "1", "long_name": "breakage generation (0 = original)"}),
    }


def build_dataset(series: dict, particles, attrs: dict, extra_vars: dict | None = None):
    """Assemble a Dataset: time series on ``time`` (keys of :data:`TIME_SERIES` or extra with
    (units, long_name)), final particle state on ``particle``, provenance in attrs."""
    import xarray as xr

    import dem

    data_vars = {}
    t = np.asarray(series["time"], dtype=float)
    for name, values in series.items():
        if name == "time":
            continue
        values, units, long_name = values
        data_vars[name] = (("time",), np.asarray(values), {"units": units, "long_name": long_name})
    data_vars.update(particle_dataset_vars(particles))
    if extra_vars:
        data_vars.update(extra_vars)
    ds = xr.Dataset(data_vars, coords={
        "time": ("time", t, {"units": "s", "long_name": "simulated time"}),
        "xyz": ("xyz", np.array(["x", "y", "z"]), {"units": "1", "long_name": "axis"}),
        "particle": ("particle", np.arange(particles.n),
                     {"units": "1", "long_name": "particle index"})})
    ds.attrs = {k: _attr_value(v) for k, v in attrs.items()}
    ds.attrs.setdefault("package", "multiscale-breakage dem")
    ds.attrs.setdefault("package_version", getattr(dem, "__version__", "0.1.0"))
    return ds


def contact_statistics_dataset(records: list[dict]):
    """Per-particle contact statistics recorded at outputs, flattened on dim ``record``."""
    import xarray as xr

    if not records:
        empty = np.zeros(0)
        t = id_ = d = fmax = coord = gen = empty
        pos = np.zeros((0, 3))
    else:
        t = np.concatenate([np.full(r["id"].shape, r["time"]) for r in records])
        id_ = np.concatenate([r["id"] for r in records])
        d = np.concatenate([r["diameter"] for r in records])
        fmax = np.concatenate([r["max_normal_force"] for r in records])
        coord = np.concatenate([r["coordination"] for r in records])
        pos = np.concatenate([r["position"] for r in records])
        gen = np.concatenate([r["generation"] for r in records])
    return xr.Dataset({
        "time": (("record",), t, {"units": "s", "long_name": "output time"}),
        "particle_id": (("record",), id_, {"units": "1", "long_name": "particle id"}),
        "diameter": (("record",), d, {"units": "m", "long_name": "particle diameter"}),
        "max_normal_force": (("record",), fmax,
                             {"units": "N", "long_name": "largest compressive normal contact "
                              "force on the particle in the output step (walls included)"}),
        "coordination": (("record",), coord,
                         {"units": "1", "long_name": "number of particle-particle contacts"}),
        "position": (("record", "xyz"), pos, {"units": "m", "long_name": "particle centre"}),
        "generation": (("record",), gen,
                       {"units": "1", "long_name": "breakage generation (0 = original)"}),
    })


def _umask() -> int:
    """The process umask, read without changing it where the system allows (Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    umask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, but brief)
    os.umask(umask)
    return umask


def _fsync(path: str | os.PathLike) -> None:
    """Flush a file (or a folder's entries) to disk; a no-op where the system refuses."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``.

    The one atomic writer of ``dem`` and ``multiscale`` (``multiscale.archive`` re-exports
    it; ``pbm``, which may import neither, keeps a private copy of the same contract).

    The temporary file is ``.NAME.XXXXXXXX.tmp`` in the target's folder (created if needed);
    it is flushed to disk, given the permissions of a normal new file (``0o666 & ~umask``)
    and renamed over ``path`` with :func:`os.replace`, which is atomic on POSIX: a reader sees
    the previous complete file or the new one, never a partial file. On any exception
    (``KeyboardInterrupt`` included) the temporary file is removed and ``path`` is untouched;
    a process killed outright (SIGKILL, power loss) may leave a ``.NAME.*.tmp`` behind, which
    later writes ignore (each takes a fresh random name).

    Parameters
    ----------
    path : path-like
        The target file.
    write : callable
        ``write(tmp)`` writes the complete file at ``tmp`` (a :class:`~pathlib.Path`).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        _fsync(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    _fsync(path.parent)
    return path


def write_netcdf(ds, path, checksums: bool = False) -> Path:
    """Write ``ds`` to netCDF atomically (temporary name beside ``path``, then rename).

    ``checksums``: store a Fletcher-32 checksum with every variable (netCDF4/HDF5), so that
    reading a damaged file fails instead of returning wrong numbers.
    """
    if checksums:
        return atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4",
                                                           encoding=checksum_encoding(ds)))
    return atomic_write(path, lambda tmp: ds.to_netcdf(tmp))


def checksum_encoding(ds) -> dict:
    """netCDF4 encoding giving every numeric array variable of ``ds`` a Fletcher-32 checksum
    (HDF5 then refuses to read a damaged chunk instead of returning wrong numbers)."""
    return {name: {"fletcher32": True, "contiguous": False} for name in ds.variables
            if ds[name].dtype.kind in "biuf" and ds[name].ndim}


def write_vtp(particles, path) -> Path:
    """Write the active particles as a VTK PolyData (.vtp) point cloud for ParaView
    (point data: radius, velocity, id, max_normal_force), atomically."""
    path = Path(path)
    n = particles.n
    x = particles.x[:n]

    def arr(a):
        return " ".join(f"{float(v):.9g}" for v in np.ravel(a))

    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">',
        "<PolyData>",
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}" NumberOfLines="0" '
        'NumberOfStrips="0" NumberOfPolys="0">',
        '<PointData Scalars="radius">',
        f'<DataArray type="Float64" Name="radius" format="ascii">{arr(particles.radius[:n])}'
        "</DataArray>",
        f'<DataArray type="Float64" Name="velocity" NumberOfComponents="3" format="ascii">'
        f"{arr(particles.v[:n])}</DataArray>",
        f'<DataArray type="Int64" Name="id" format="ascii">'
        f'{" ".join(str(int(i)) for i in particles.id[:n])}</DataArray>',
        f'<DataArray type="Float64" Name="max_normal_force" format="ascii">'
        f"{arr(particles.max_normal_force[:n])}</DataArray>",
        "</PointData>",
        f'<Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">{arr(x)}'
        "</DataArray></Points>",
        "<Verts>",
        f'<DataArray type="Int64" Name="connectivity" format="ascii">'
        f'{" ".join(str(i) for i in range(n))}</DataArray>',
        f'<DataArray type="Int64" Name="offsets" format="ascii">'
        f'{" ".join(str(i + 1) for i in range(n))}</DataArray>',
        "</Verts>",
        "</Piece>",
        "</PolyData>",
        "</VTKFile>",
    ]
    text = "\n".join(lines)
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="ascii"))
