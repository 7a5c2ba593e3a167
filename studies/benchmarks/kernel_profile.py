"""Where the DEM step spends its time: samples per compiled function and per instruction.

    python studies/benchmarks/kernel_profile.py [--tiles 10 | --bed] [--seconds 8]
                                                [--threads N] [--annotate NAME [--top 40]]
                                                [--out DIR]

numba's compiled code lives in anonymous memory that ``perf`` cannot name, and a timer around
each part of a step changes what it times. This script runs the one-thread kernel
(``dem.kernel._advance``) in a subprocess under ``perf record -e cpu-clock`` - a software
clock, so it works in virtual machines without hardware counters - pinned to one core, on the
state of ``kernel_ab.py`` (30 000 spheres in tiles with the platen started, or ``--bed``: the
300-sphere bed at the end of its compression), each call of 150 steps starting from a copy of
that state, for ``--seconds``. With ``--threads N`` it runs the threaded kernel
(``dem.parallel._advance_threads``, N ranges on N threads; not pinned for N > 1, and perf
samples every thread): ``--threads 1`` shows what the threaded step costs over
``_advance`` on one thread. The subprocess compiles into a fresh ``NUMBA_CACHE_DIR``, so
that each library's object code is in memory: its symbol table (``nm -S``) gives every
function's size and numba gives its address. From those it writes perf's map of JIT code
(``/tmp/perf-PID.map``) and a copy of each function's code bytes into ``--out``. perf starts
with its events off (``-D -1``) and the subprocess switches them on through perf's control
FIFO (``--control``) only for the timed calls: the set-up (the state's own steps, with
``_advance``) and the compile are not sampled.

Printed: each function's share of the samples that fell in the kernel's code (names
demangled, ``dem.forces._pair_loop``; a function LLVM inlined counts as its caller), and with
``--annotate NAME`` the ``--top`` hottest instructions of the function whose name contains
NAME (``objdump`` of its bytes; a sample is charged to the instruction after the one that
held up retirement - behind a square root, a division or a load that missed).

Needs ``perf`` (Debian: ``apt-get install linux-perf``) and binutils (``nm``, ``objdump``).
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import gc
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def demangle(symbol: str) -> str:
    """``_ZN3dem6forces10_pair_loopB3v44...`` -> ``dem.forces._pair_loop`` (numba's Itanium-style
    names: length-prefixed parts up to the first ``B`` or ``E``)."""
    if not symbol.startswith("_ZN"):
        return symbol
    parts, i = [], 3
    while i < len(symbol) and symbol[i].isdigit():
        j = i
        while symbol[j].isdigit():
            j += 1
        n = int(symbol[i:j])
        parts.append(symbol[j:j + n])
        i = j + n
    return ".".join(parts) or symbol


def _jit_functions() -> list[tuple[int, int, str]]:
    """(address, size, symbol) of every function in the object code of every compiled
    dispatcher's library (this process compiled them, so the objects are in memory)."""
    from numba.core.registry import CPUDispatcher

    rows, seen = set(), set()
    for obj in gc.get_objects():
        if not isinstance(obj, CPUDispatcher):
            continue
        for cres in obj.overloads.values():
            lib = cres.library
            if id(lib) in seen:
                continue
            seen.add(id(lib))
            try:
                code = lib._get_compiled_object()
            except RuntimeError:  # loaded from a cache: no object code kept
                continue
            with tempfile.NamedTemporaryFile(suffix=".o") as fh:
                fh.write(code)
                fh.flush()
                listing = subprocess.run(["nm", "-S", "--defined-only", fh.name],
                                         capture_output=True, text=True, check=True).stdout
            for line in listing.splitlines():
                parts = line.split()
                if len(parts) == 4 and parts[2] in "tT":
                    address = lib.get_pointer_to_function(parts[3])
                    if address:
                        rows.add((address, int(parts[1], 16), parts[3]))
    return sorted(rows)


def _perf_control(out: Path, command: str) -> None:
    """Send ``command`` (``enable``, ``disable``) to the perf recording this process runs
    under, through the FIFOs :func:`main` made in ``out``, and wait for perf's ``ack``."""
    with open(out / "perf.ctl", "w") as ctl:
        ctl.write(command + "\n")
    with open(out / "perf.ack") as ack:
        reply = ack.readline().strip()
    if reply != "ack":
        raise SystemExit(f"perf did not acknowledge {command!r} (replied {reply!r})")


def worker(tiles: int, bed: bool, seconds: float, out: Path, threads: int = 0) -> None:
    """The profiled process: build the state, compile, write the JIT map and code bytes, then
    run 150-step kernel calls from copies of the state for ``seconds`` (``threads`` 0: the
    one-thread kernel; else the threaded kernel with that many ranges and threads), with
    perf's sampling on for those calls only."""
    import kernel_ab

    import dem.kernel as K
    from dem.parallel import _advance_threads

    kernel = _advance_threads if threads else K._advance
    threads = max(threads, 1)

    sim = kernel_ab.compressed_bed() if bed else kernel_ab.tiles_state(tiles)
    start = kernel_ab.state(sim)
    kernel_ab.call(kernel, {k: a.copy() for k, a in start.items()}, 1, threads)
    rows = _jit_functions()
    out.mkdir(parents=True, exist_ok=True)
    with open(f"/tmp/perf-{os.getpid()}.map", "w") as perf_map, open(out / "map.txt", "w") as m:
        for address, size, symbol in rows:
            perf_map.write(f"{address:x} {size:x} {symbol}\n")
            m.write(f"{address:x} {size:x} {symbol}\n")
            (out / f"{address:x}.bin").write_bytes(ctypes.string_at(address, size))
    _perf_control(out, "enable")
    t0 = time.perf_counter()
    steps = 0
    while time.perf_counter() - t0 < seconds:
        status = kernel_ab.call(kernel, {k: a.copy() for k, a in start.items()}, 150, threads)
        if status != K.OK:
            raise SystemExit(f"kernel status {status} ({K.STATUS_NAMES[status]})")
        steps += 150
    _perf_control(out, "disable")
    print(f"{sim.n} particles, {steps} steps profiled", file=sys.stderr)


def _samples(out: Path) -> collections.Counter:
    listing = subprocess.run(["perf", "script", "-i", str(out / "perf.data"), "-F", "ip"],
                             capture_output=True, text=True, check=True).stdout
    return collections.Counter(int(ip, 16) for ip in listing.split())


def report(out: Path, annotate: str | None, top: int) -> None:
    """Shares per function and, with ``annotate``, the hottest instructions of one."""
    rows = []
    for line in (out / "map.txt").read_text().splitlines():
        address, size, symbol = line.split()
        rows.append((int(address, 16), int(size, 16), symbol))
    ips = _samples(out)
    per = collections.Counter()
    for address, size, symbol in rows:
        per[symbol] += sum(c for ip, c in ips.items() if address <= ip < address + size)
    total = sum(per.values())
    print(f"{total} samples in the kernel's code ({sum(ips.values())} in all)")
    for symbol, count in per.most_common():
        if count >= 0.002 * total:
            print(f"  {100 * count / total:5.1f} %  {demangle(symbol)}")
    if not annotate:
        return
    found = [r for r in rows if annotate in demangle(r[2]) and r[2].startswith("_ZN")]
    if not found:
        raise SystemExit(f"no compiled function named like {annotate!r}")
    address, size, symbol = max(found, key=lambda r: per[r[2]])
    listing = subprocess.run(["objdump", "-D", "-b", "binary", "-mi386:x86-64",
                              f"--adjust-vma={address:#x}", str(out / f"{address:x}.bin")],
                             capture_output=True, text=True, check=True).stdout
    own = max(per[symbol], 1)
    lines = []
    for line in listing.splitlines():
        head, _, rest = line.strip().partition(":")
        try:
            ip = int(head, 16)
        except ValueError:
            continue
        lines.append((ip, rest.strip()))
    print(f"\n{demangle(symbol)}: {per[symbol]} samples; hottest {top} instructions")
    for ip, text in sorted(sorted(lines, key=lambda t: -ips.get(t[0], 0))[:top]):
        print(f"  {100 * ips.get(ip, 0) / own:5.1f} %  {ip - address:#7x}  {text}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tiles", type=int, default=10)
    ap.add_argument("--bed", action="store_true")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--annotate", default=None)
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--out", type=Path, default=Path(tempfile.gettempdir()) / "kernel_profile")
    ap.add_argument("--threads", type=int, default=0,
                    help="profile the threaded kernel with this many ranges and threads")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.tiles, args.bed, args.seconds, args.out, args.threads)
        return 0
    for tool in ("perf", "nm", "objdump"):
        if shutil.which(tool) is None:
            raise SystemExit(f"{tool} not found (perf: apt-get install linux-perf; nm, objdump: "
                             f"binutils)")
    args.out.mkdir(parents=True, exist_ok=True)
    for fifo in ("perf.ctl", "perf.ack"):
        (args.out / fifo).unlink(missing_ok=True)
        os.mkfifo(args.out / fifo)
    env = {**os.environ, "NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="numba-profile-")}
    pin = ["taskset", "-c", str(min(os.sched_getaffinity(0)))] \
        if shutil.which("taskset") and args.threads <= 1 else []
    cmd = [*pin, "perf", "record", "-q", "-e", "cpu-clock", "-F", "5000", "-D", "-1",
           "--control", f"fifo:{args.out / 'perf.ctl'},{args.out / 'perf.ack'}", "-o",
           str(args.out / "perf.data"), sys.executable, str(Path(__file__).resolve()),
           "--worker", "--tiles", str(args.tiles), "--seconds", str(args.seconds), "--out",
           str(args.out), "--threads", str(args.threads), *(["--bed"] if args.bed else [])]
    try:
        subprocess.run(cmd, check=True, env=env)
    finally:
        shutil.rmtree(env["NUMBA_CACHE_DIR"], ignore_errors=True)
    report(args.out, args.annotate, args.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
