"""Checkpoints of a running simulation: the whole state in one netCDF file, written atomically.

A checkpoint holds everything the next kernel step depends on - every particle array at full
capacity, the neighbour and contact-history arrays, the wall state, the kernel parameters, the
scheduler's pending events (time, priority, sequence number, name, data), the output records,
the break handler's event log, fines reservoir and random-generator state - plus the scenario's
own state (its phase and the numbers it carries between phases) and the run's parameters. A run
restored from it continues bit-identically: the same events in the same order, the same draws,
the same final state (checked by ``tests/test_checkpoint.py``).

Event handlers are code, not data: the file stores the names of the pending events and the
resuming scenario binds each name to its handler again (:meth:`Scheduler.restore`).

:class:`Checkpointer` writes them through the event scheduler: a ``checkpoint`` event every
``interval`` simulated seconds, one at every phase change (``save``), and one when a stop is
requested (``stop_requested()`` true after an event: SIGINT/SIGTERM or a stop file), after
which the run raises :class:`~dem.errors.RunInterrupted`. Files are ``ckpt_NNNNNN.nc`` in one
folder; the newest ``keep`` are kept. :func:`newest_checkpoint` skips files that do not load.
The files contain only numbers and JSON text: nothing in them is executed. Every variable
carries a Fletcher-32 checksum, so a damaged file fails to load (and is skipped) rather than
resuming from wrong numbers.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dem.errors import CheckpointError, RunInterrupted
from dem.events import OUTPUT
from dem.particles import FLOAT_FIELDS, INT_FIELDS, VECTOR_FIELDS

__all__ = ["Checkpoint", "Checkpointer", "load_checkpoint", "newest_checkpoint"]

#: Format written. Format 1 also saved the pair list's constants (``s_pair_c``), which the
#: kernel no longer keeps; its files are read as format 2 (that array ignored).
FORMAT_VERSION = 2
#: Formats read.
FORMATS_READ = (1, 2)
#: Simulation arrays saved whole (the kernel's working state besides the particles); ``wall_h``
#: particle-major (:func:`_wall_major`).
SIM_ARRAYS = ("pair_i", "pair_j", "pair_h", "pair_start", "pw_c", "wall_h")
#: Small simulation arrays, saved as JSON text (exact: floats are written with repr).
SIM_SMALL = ("wall_force", "wall_force_sum", "wall_kind", "wall_geom", "wall_vel", "err",
             "fparams", "iparams", "box", "consts", "_wall_origin")
SIM_SCALARS = ("dt", "_t_base", "_step_base", "skin", "kernel_seconds", "steps_run",
               "particle_steps", "rayleigh_time", "break_criterion")
_NAME = re.compile(r"^ckpt_(\d{6})\.nc$")


def _json(value) -> str:
    return json.dumps(value, allow_nan=True, default=_plain)


def _plain(v):
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not checkpoint data")


def _ragged(arrays: list, dtype, trailing: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    counts = np.array([len(a) for a in arrays], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    flat = (np.concatenate([np.asarray(a, dtype=dtype).reshape((-1,) + trailing)
                            for a in arrays]) if arrays else np.zeros((0,) + trailing, dtype))
    return flat, offsets


def _unragged(flat: np.ndarray, offsets: np.ndarray) -> list:
    return [flat[offsets[k]:offsets[k + 1]].copy() for k in range(len(offsets) - 1)]


def _columns(lists: dict[str, list], prefix: str, dim: str) -> dict:
    """Equal-length lists of scalars or (3,) vectors as variables on ``dim``."""
    out = {}
    for name, values in lists.items():
        a = np.asarray(values)
        if a.size == 0:
            a = np.zeros(0)
        dims = (dim,) if a.ndim == 1 else (dim, f"{prefix}{name}_col")
        out[f"{prefix}{name}"] = (dims, a)
    return out


def _lists(ds, prefix: str) -> dict[str, list]:
    return {name[len(prefix):]: list(ds[name].values) for name in ds.data_vars
            if name.startswith(prefix)}


class Checkpoint:
    """A loaded checkpoint: ``path``, ``phase``, ``time``, ``scenario`` state (dict) and
    ``params`` of the run; :meth:`restore` puts it into a freshly built simulation."""

    def __init__(self, path: Path, ds) -> None:
        self.path = path
        self.ds = ds
        a = ds.attrs
        self.phase = str(a["phase"])
        self.time = float(a["time_s"])
        self.scenario = json.loads(a["scenario_json"])
        self.params = json.loads(a["params_json"])
        self.number = int(a["number"])

    def check_params(self, params: dict) -> None:
        """Refuse to resume a run with other parameters than the checkpoint's."""
        expected = json.loads(_json(params))
        if expected != self.params:
            diff = sorted(k for k in set(expected) | set(self.params)
                          if expected.get(k) != self.params.get(k))
            shown = ", ".join(f"{k}: checkpoint {self.params.get(k)!r}, run {expected.get(k)!r}"
                              for k in diff[:6])
            raise CheckpointError(f"{self.path}: written by a run with other parameters "
                                  f"({shown}); delete it or run with the same configuration")

    def restore(self, sim, handler=None,
                handlers: dict[str, Callable] | None = None) -> None:
        """Overwrite ``sim`` (and the break ``handler``) with the saved state and put the
        pending events back, each bound to ``handlers[name]``."""
        ds = self.ds
        p = sim.particles
        floats = ds["p_float"].values
        for k, name in enumerate(VECTOR_FIELDS):
            setattr(p, name, np.ascontiguousarray(floats[:, 3 * k:3 * k + 3]))
        for k, name in enumerate(FLOAT_FIELDS):
            setattr(p, name, np.ascontiguousarray(floats[:, 3 * len(VECTOR_FIELDS) + k]))
        for k, name in enumerate(INT_FIELDS):
            setattr(p, name, np.ascontiguousarray(ds["p_int"].values[:, k]))
        p.n = int(ds.attrs["p_n"])
        p.next_id = int(ds.attrs["p_next_id"])
        for name in SIM_ARRAYS:
            setattr(sim, name, np.array(ds[f"s_{name}"].values))
        sim.wall_h = _wall_major(sim.wall_h, sim.wall_history().shape[0])
        scalars = json.loads(ds.attrs["sim_json"])
        for name in SIM_SCALARS:
            setattr(sim, name, scalars[name])
        for name, (dtype, values) in scalars["arrays"].items():
            setattr(sim, name, np.array(values, dtype=dtype))
        sim.records = _lists(ds, "rec_")
        sim.contact_records = []
        if "cr_time" in ds:
            off = ds["cr_offset"].values
            fields = [v[3:] for v in ds.data_vars if v.startswith("cr_")
                      and v not in ("cr_time", "cr_offset")]
            cols = {f: _unragged(ds[f"cr_{f}"].values, off) for f in fields}
            for k, t in enumerate(ds["cr_time"].values):
                rec = {"time": float(t)}
                rec.update({f: cols[f][k] for f in fields})
                sim.contact_records.append(rec)
        queue = json.loads(ds.attrs["queue_json"])
        sim.scheduler.restore(scalars["scheduler_now"], [tuple(e) for e in queue["entries"]],
                              queue["next_seq"], handlers or {})
        sim.last_checkpoint = (str(self.path), self.time)
        if handler is not None:
            self._restore_handler(handler)

    def _restore_handler(self, h) -> None:
        ds = self.ds
        state = json.loads(ds.attrs["handler_json"])
        h.rng.bit_generator.state = state["rng"]
        h.fines_mass = state["fines_mass"]
        h.fines_momentum = np.asarray(state["fines_momentum"], dtype=float)
        h.initial_mass = state["initial_mass"]
        h.event_seconds = state["event_seconds"]
        h.dt_changes = [tuple(c) for c in state["dt_changes"]]
        events = _lists(ds, "ev_")
        h.events = {name: events.get(name, []) for name in h.events}
        h.series = {name: values for name, values in _lists(ds, "se_").items()}
        h.fragment_diameters = _unragged(ds["frag_diameter"].values, ds["frag_offset"].values)
        h.fragment_ids = _unragged(ds["frag_id"].values, ds["frag_offset"].values)


def _dataset(sim, handler, phase: str, scenario: dict, params: dict, number: int):
    import xarray as xr

    p = sim.particles
    vars_ = {
        "p_float": (("capacity", "p_float_field"), np.column_stack(
            [getattr(p, name) for name in VECTOR_FIELDS + FLOAT_FIELDS])),
        "p_int": (("capacity", "p_int_field"), np.column_stack(
            [getattr(p, name) for name in INT_FIELDS])),
    }
    for name in SIM_ARRAYS:
        a = (_particle_major(sim.wall_history()) if name == "wall_h"
             else np.asarray(getattr(sim, name)))
        vars_[f"s_{name}"] = (tuple(f"s_{name}_{k}" for k in range(a.ndim)), a)
    vars_.update(_columns(sim.records, "rec_", "output"))
    if sim.contact_records:
        recs = sim.contact_records
        vars_["cr_time"] = (("contact_record",), np.array([r["time"] for r in recs]))
        for f in recs[0]:
            if f == "time":
                continue
            first = np.asarray(recs[0][f])
            flat, off = _ragged([r[f] for r in recs], first.dtype, first.shape[1:])
            vars_[f"cr_{f}"] = (("contact_row",) + (("xyz",) if flat.ndim == 2 else ()), flat)
        vars_["cr_offset"] = (("contact_record_edge",), off)
    entries, next_seq = sim.scheduler.snapshot(exclude=("stop",))
    attrs = {
        "checkpoint_format": FORMAT_VERSION, "phase": phase, "time_s": sim.time,
        "number": number, "p_n": p.n, "p_next_id": p.next_id,
        "sim_json": _json({**{k: getattr(sim, k) for k in SIM_SCALARS},
                           "scheduler_now": sim.scheduler.now,
                           "arrays": {k: (str(getattr(sim, k).dtype), getattr(sim, k))
                                      for k in SIM_SMALL}}),
        "particle_float_fields": " ".join(VECTOR_FIELDS + FLOAT_FIELDS),
        "particle_int_fields": " ".join(INT_FIELDS),
        "queue_json": _json({"entries": entries, "next_seq": next_seq}),
        "scenario_json": _json(scenario), "params_json": _json(params),
        "title": "dem checkpoint (resume with the scenario that wrote it)",
    }
    if handler is not None:
        vars_.update(_columns(handler.events, "ev_", "event"))
        vars_.update(_columns(handler.series, "se_", "series"))
        flat, off = _ragged(handler.fragment_diameters, float)
        ids, _ = _ragged(handler.fragment_ids, np.int64)
        vars_["frag_diameter"] = (("fragment",), flat)
        vars_["frag_id"] = (("fragment",), ids)
        vars_["frag_offset"] = (("event_edge",), off)
        attrs["handler_json"] = _json({
            "rng": handler.rng.bit_generator.state, "fines_mass": handler.fines_mass,
            "fines_momentum": handler.fines_momentum, "initial_mass": handler.initial_mass,
            "event_seconds": handler.event_seconds, "dt_changes": handler.dt_changes})
    return xr.Dataset(vars_, attrs=attrs)


def load_checkpoint(path) -> Checkpoint:
    """Read a checkpoint file (all into memory); :class:`CheckpointError` if it is not one."""
    import xarray as xr

    path = Path(path)
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            ds = ds.load()
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({exc})") from exc
    fmt = ds.attrs.get("checkpoint_format")
    if fmt not in FORMATS_READ:
        fmt = fmt.item() if isinstance(fmt, np.generic) else fmt  # 3, not np.int64(3)
        raise CheckpointError(f"{path}: checkpoint format {fmt!r}, this version reads "
                              f"{' and '.join(map(str, FORMATS_READ))}")
    try:
        return Checkpoint(path, ds)
    except (KeyError, ValueError) as exc:
        raise CheckpointError(f"{path}: incomplete checkpoint ({exc})") from exc


def _particle_major(history: np.ndarray) -> np.ndarray:
    """Wall shear histories (W, cap, 3) (:meth:`dem.simulation.Simulation.wall_history`) as
    checkpoints keep them: particle-major, row p W + k of (cap W, 3), the engine's layout when
    formats 1 and 2 were defined."""
    return np.swapaxes(history, 0, 1).reshape(-1, 3)


def _wall_major(wall_h: np.ndarray, n_walls: int) -> np.ndarray:
    """The inverse of :func:`_particle_major`: a checkpoint's (cap W, 3) rows in the engine's
    wall-major layout (row k cap + p)."""
    return np.ascontiguousarray(np.swapaxes(wall_h.reshape(-1, n_walls, 3), 0, 1)).reshape(-1, 3)


def checkpoint_files(directory) -> list[Path]:
    """Checkpoint files of ``directory``, newest (highest number) first."""
    d = Path(directory)
    if not d.is_dir():
        return []
    files = [f for f in d.iterdir() if _NAME.match(f.name)]
    return sorted(files, key=checkpoint_number, reverse=True)


def checkpoint_number(path) -> int:
    """The sequence number in a checkpoint file's name (``ckpt_000012.nc`` -> 12)."""
    return int(_NAME.match(Path(path).name).group(1))


def newest_checkpoint(directory) -> Checkpoint | None:
    """The newest checkpoint of ``directory`` that loads (invalid ones are skipped with a
    warning naming them), or None."""
    for f in checkpoint_files(directory):
        try:
            return load_checkpoint(f)
        except CheckpointError as exc:
            warnings.warn(f"skipping checkpoint: {exc}", stacklevel=2)
    return None


class Checkpointer:
    """Writes checkpoints of one run into ``directory``.

    Parameters
    ----------
    directory : path-like
    interval : float
        Simulated seconds between periodic checkpoints (0: only at phase changes and stops).
    keep : int
        Newest checkpoints kept (older ones are deleted after a newer one is complete).
    params : dict
        The run's parameters (JSON-able); a resume with other parameters is refused.
    stop_requested : callable, optional
        ``stop_requested() -> bool``, asked after every event: true writes a checkpoint and
        raises :class:`~dem.errors.RunInterrupted`.
    """

    def __init__(self, directory, interval: float = 0.0, keep: int = 2,
                 params: dict | None = None,
                 stop_requested: Callable[[], bool] | None = None) -> None:
        if not (interval >= 0 and math.isfinite(interval)):
            raise CheckpointError(f"checkpoint interval must be >= 0 s, got {interval}")
        if keep < 1:
            raise CheckpointError("keep at least one checkpoint")
        self.directory = Path(directory)
        self.interval = float(interval)
        self.keep = int(keep)
        self.params = dict(params or {})
        self.stop_requested = stop_requested
        existing = checkpoint_files(self.directory)
        self.number = checkpoint_number(existing[0]) if existing else 0
        self.sim = None
        self.handler = None
        self.scenario: dict = {}
        self.written: list[Path] = []
        self.write_seconds = 0.0

    def bind(self, sim, handler, scenario: dict) -> Checkpointer:
        """Checkpoint ``sim`` (and its break ``handler``); ``scenario`` is the scenario's
        state dict, saved as it is at each checkpoint (the scenario keeps it current)."""
        self.sim, self.handler, self.scenario = sim, handler, scenario
        sim.after_event = self._after_event
        return self

    def start(self, sim) -> None:
        """Schedule the periodic checkpoint event on ``sim``'s current scheduler."""
        if self.interval > 0:
            sim.schedule(sim.time + self.interval, self.event_handler, OUTPUT, "checkpoint")

    def event_handler(self, event) -> None:
        """The periodic ``checkpoint`` event: schedule the next one, then save."""
        self.sim.schedule(event.time + self.interval, self.event_handler, OUTPUT, "checkpoint")
        self.save(self.scenario.get("phase", "running"))

    def save(self, phase: str) -> Path:
        """Write a checkpoint now (atomically); returns its path."""
        import time

        from dem.results import write_netcdf

        t0 = time.perf_counter()
        self.number += 1
        ds = _dataset(self.sim, self.handler, phase, self.scenario, self.params, self.number)
        path = write_netcdf(ds, self.directory / f"ckpt_{self.number:06d}.nc", checksums=True)
        self.sim.last_checkpoint = (str(path), self.sim.time)
        self.written.append(path)
        for old in checkpoint_files(self.directory)[self.keep:]:
            old.unlink(missing_ok=True)
        self.write_seconds += time.perf_counter() - t0
        return path

    def _after_event(self, sim) -> None:
        if self.stop_requested is not None and self.stop_requested():
            path = self.save(self.scenario.get("phase", "running"))
            raise RunInterrupted(f"stopped on request at t = {sim.time:.6g} s; checkpoint "
                                 f"{path}", checkpoint=path, time=sim.time)

