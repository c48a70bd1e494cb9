#!/usr/bin/env python3
"""Where the engine's time goes, kernel by kernel and instruction by instruction (Linux ``perf``).

    python3 benchmarks/perf_profile.py --n 50000 --steps 2500
    python3 benchmarks/perf_profile.py --annotate force_loop --top 30
    python3 benchmarks/perf_profile.py --from-run phase_15us.h5 --steps 1500   # a late phase (whole_run.py)

perf cannot name numba's JIT code: its samples fall in anonymous memory.
This script compiles the kernels afresh (a temporary numba cache, so that
the code objects are in memory), writes ``/tmp/perf-<pid>.map`` with the
address range of every compiled function of ``granmech.engine``'s modules
and records the stepping loop of the ``granmech
bench`` workload with ``perf record -p``.  It prints the share of the
samples per kernel (the shares are ratios within one run, so they stay
comparable while the machine's speed drifts, where wall times do not).

``--annotate KERNEL`` also dumps that kernel's machine code from memory,
disassembles it with ``objdump`` and prints its hottest instructions with
their sample counts (a load that waits for a cache miss shows as a hot
instruction just after it).

Needs ``perf`` (linux-perf) and ``objdump`` (binutils); refuses clearly
without them.  The names of the parallel regions are those numba gives them
(``..._numba_parfor_gufunc_...``) under the dispatcher that owns them.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import ctypes
import os
import shutil
import subprocess
import sys
import tempfile
import time

# the map needs the code of this process: compile afresh into a throw-away cache
_CACHE = tempfile.mkdtemp(prefix="granmech-perf-cache-")
os.environ["NUMBA_CACHE_DIR"] = _CACHE

#: labels for the parallel regions that dominate a step (matched on the owner)
KERNELS = {
    "force_loop": "force_kick",
    "kick": "kick",
    "list_build": "_verlet_rows",
}


def _functions() -> list[tuple[int, int, str]]:
    """(address, size, name) of every compiled function of the engine modules."""
    from numba.core.registry import CPUDispatcher

    import granmech.engine.energy as ge
    import granmech.engine.forces as gf
    import granmech.engine.kick as gk
    import granmech.engine.neighbors as gn

    # a function ends where the next one of its library begins; the last one
    # of a library gets LAST_SIZE (MCJIT does not expose the section sizes)
    LAST_SIZE = 0x4000
    out: dict[int, tuple[int, str]] = {}
    for mod in (ge, gf, gk, gn):
        for name in dir(mod):
            disp = getattr(mod, name)
            if not isinstance(disp, CPUDispatcher):
                continue
            for cres in disp.overloads.values():
                libs = [cres.library] + list(getattr(cres.library, "_linking_libraries", []))
                for lib in libs:
                    module = getattr(lib, "_final_module", None)
                    if module is None:
                        continue
                    here = []
                    for fn in module.functions:
                        if fn.is_declaration:
                            continue
                        try:
                            a = lib.get_pointer_to_function(fn.name)
                        except Exception:      # not materialised in this library
                            continue
                        if a:
                            here.append((a, f"{name}:{fn.name}"))
                    here.sort()
                    for k, (a, nm) in enumerate(here):
                        size = here[k + 1][0] - a if k + 1 < len(here) else LAST_SIZE
                        out[a] = (min(size, 0x100000), nm)
    items = sorted(out.items())
    # no range may run into the next function (of any library)
    return [(a, min(size, items[k + 1][0] - a) if k + 1 < len(items) else size, nm)
            for k, (a, (size, nm)) in enumerate(items)]


def _owner(sym: str) -> str:
    return sym.split(":", 1)[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50_000, help="grains")
    ap.add_argument("--phi", type=float, default=0.267)
    ap.add_argument("--steps", type=int, default=2500, help="steps recorded")
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--no-ledger", action="store_true", help="run without the energy ledger")
    ap.add_argument("--from-run", metavar="FILE.h5", help="profile from this impact run file's checkpoint "
                    "(e.g. a phase file of whole_run.py: a late phase) instead of the bench state")
    ap.add_argument("--annotate", choices=sorted(KERNELS), help="hottest instructions of a kernel")
    ap.add_argument("--top", type=int, default=25, help="rows of each table")
    ap.add_argument("--out", default=None, help="perf.data path (default: a temporary file)")
    a = ap.parse_args(argv)
    for tool in ("perf", "objdump") if a.annotate else ("perf",):
        if shutil.which(tool) is None:
            print(f"perf_profile: '{tool}' is not installed (Debian: linux-perf, binutils)", file=sys.stderr)
            return 2

    if a.from_run:
        import whole_run
        sim = whole_run.restore_simulation(a.from_run, ledger=not a.no_ledger)
    else:
        from granmech.bench import bench_state
        from granmech.engine import Simulation
        from granmech.material import Material

        mat = Material()
        state, _ = bench_state(mat, phi=a.phi, n=a.n)
        sim = Simulation(state, mat, ledger=not a.no_ledger)
    state = sim.state
    print(f"{state.n} bodies; compiling and warming up ({a.warmup} steps) ...", flush=True)
    sim.run(a.warmup)
    funcs = _functions()
    with open(f"/tmp/perf-{os.getpid()}.map", "w") as fh:
        for addr, size, nm in funcs:
            fh.write(f"{addr:x} {size:x} {nm}\n")
    data = a.out or os.path.join(_CACHE, "perf.data")
    # a generous window: perf stops on its own when the sleep ends
    est = max(5.0, 3.0 * state.n * a.steps / 1.5e7)
    rec = subprocess.Popen(["perf", "record", "-q", "-e", "cpu-clock", "-p", str(os.getpid()),
                            "-o", data, "--", "sleep", f"{est:.0f}"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(1.0)                     # let perf attach
    t0 = time.perf_counter()
    sim.run(a.steps)
    wall = time.perf_counter() - t0
    print(f"recorded {a.steps} steps: {state.n * a.steps / wall:.3e} grain-steps/s "
          f"(perf attached; the rate is lower than unprofiled)", flush=True)
    if a.annotate:                      # copy the code out before perf (and we) move on
        want = KERNELS[a.annotate]
        cands = [(addr, size, nm) for addr, size, nm in funcs
                 if _owner(nm) == want and "parfor_gufunc" in nm
                 and not nm.split(":", 1)[1].startswith(("cfunc", "_ZN7cpython", "__gufunc__", ".kernel"))]
        code = {addr: (size, nm, ctypes.string_at(addr, size)) for addr, size, nm in cands}
    rec.wait()
    if rec.returncode not in (0, None):
        print(rec.stderr.read().decode(errors="replace"), file=sys.stderr)
    ips = collections.Counter()
    script = subprocess.run(["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True)
    for line in script.stdout.split():
        try:
            ips[int(line, 16)] += 1
        except ValueError:
            pass
    total = sum(ips.values())
    if total == 0:
        print("perf recorded no samples (is perf_event_paranoid too strict? "
              "`sysctl kernel.perf_event_paranoid=1`)", file=sys.stderr)
        return 1
    starts = [f[0] for f in funcs]
    per_fn = collections.Counter()
    outside = 0
    for ip, c in ips.items():
        k = bisect.bisect_right(starts, ip) - 1
        if k >= 0 and ip < funcs[k][0] + funcs[k][1]:
            per_fn[funcs[k][2]] += c
        else:
            outside += c
    print(f"\n{total} samples; share per compiled function (engine code {100 * (total - outside) / total:.1f} %, "
          f"the rest: Python, OpenMP waits, libraries)")
    for nm, c in per_fn.most_common(a.top):
        print(f"  {100 * c / total:6.2f} %  {nm[:110]}")
    if a.annotate:
        for addr, (size, nm, blob) in code.items():
            hits = {ip: c for ip, c in ips.items() if addr <= ip < addr + size}
            n_hits = sum(hits.values())
            if n_hits < 0.01 * total:
                continue
            path = os.path.join(_CACHE, f"code_{addr:x}.bin")
            with open(path, "wb") as fh:
                fh.write(blob)
            dis = subprocess.run(["objdump", "-D", "-b", "binary", "-mi386:x86-64",
                                  f"--adjust-vma={addr:#x}", path], capture_output=True, text=True).stdout
            rows = []
            for line in dis.splitlines():
                head = line.split(":", 1)
                try:
                    ia = int(head[0].strip(), 16)
                except ValueError:
                    continue
                if ia in hits:
                    rows.append((hits[ia], line.strip()))
            print(f"\n{a.annotate}: {nm[:90]} ({100 * n_hits / total:.1f} % of all samples); hottest instructions:")
            for c, line in sorted(rows, reverse=True)[:a.top]:
                print(f"  {100 * c / n_hits:5.1f} %  {line[:100]}")
    os.remove(f"/tmp/perf-{os.getpid()}.map")
    shutil.rmtree(_CACHE, ignore_errors=True)     # the fresh cache (and perf.data unless --out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
