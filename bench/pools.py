"""How long a pool of worker processes takes to start (salctl/workers.py), with the fork server
importing torch and the simulators once (`salctl.workers.PRELOAD`) and without (each worker
importing them itself), each mode in a fresh process so that each starts its own fork server.

    .venv/bin/python bench/pools.py [--workers 2] [--pools 4] [--json]

Every pool's workers import what a collector or evaluator worker imports (the worker modules
and Meta-World), answer one command and close. The first pool of a process also starts the fork
server; the pools after it show what every later collector, evaluator or resume pays.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time


def _target(conn) -> None:
    import salctl.decoupled  # noqa: F401  what the worker targets import
    import salctl.envs.collector  # noqa: F401
    import salctl.envs.mw  # noqa: F401
    import salctl.evaluation  # noqa: F401
    from salctl.workers import serve

    serve(conn, lambda cmd, arg: arg)


def _measure(workers: int, pools: int, preload: bool) -> list[float]:
    import salctl.workers as w

    if not preload:
        w.PRELOAD = ()
    out = []
    for _ in range(pools):
        t0 = time.monotonic()
        pool = w.WorkerPool(_target, [()] * workers, "bench")
        pool.replies()
        pool.send("ping", 1)
        pool.replies()
        pool.close()
        out.append(time.monotonic() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--pools", type=int, default=4)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--mode", choices=("preload", "plain"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.mode:  # one mode, in this process (the parent below starts one per mode)
        print(json.dumps(_measure(a.workers, a.pools, a.mode == "preload")))
        return 0
    rows = {}
    for mode in ("plain", "preload"):
        p = subprocess.run([sys.executable, __file__, "--mode", mode, "--workers", str(a.workers),
                            "--pools", str(a.pools)], capture_output=True, text=True, check=True)
        rows[mode] = json.loads(p.stdout.strip().splitlines()[-1])
    if a.json:
        print(json.dumps(rows))
        return 0
    print(f"pool of {a.workers} workers: seconds to start, answer and close ({a.pools} pools in one process)")
    for mode, secs in rows.items():
        later = secs[1:] or secs
        print(f"  {mode:8s} first {secs[0]:5.2f} s   later {min(later):5.2f}-{max(later):5.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
