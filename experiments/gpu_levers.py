"""The GPU's compile and run levers (issue 21, item 3): one lever per process, one JSON per lever.

    XLA_FLAGS="--xla_gpu_autotune_level=0" python experiments/gpu_levers.py --lever autotune0 --out DIR [--chunk]
    python experiments/gpu_levers.py --lever unroll4 --unroll 4 --out DIR

XLA reads ``XLA_FLAGS`` once, when its backend starts, so a lever given as an XLA flag needs a process of its own;
``--unroll`` is a lever of the program (steps per iteration of the rollout's scan). Measured, per lever:

- **rollout**: the shape of one Phase I pass on the GPU, where a pass is latency-bound (a few hundred worlds
  stepped 1,000 times in sequence): hopper, a different φ per world, uniform random actions, ``--worlds`` worlds
  (default 204: 3 seeds × 17 points × 4 episodes of the paper preset) × ``--steps`` steps; its cold compile
  seconds, and its run seconds (median of ``--repeats`` calls after a warm-up) and milliseconds per step;
- with ``--chunk``: the WR²L training chunk of hopper's paper preset, its lowering and cold compile seconds
  (:func:`wr2l_jax.bench.compile_report.run_report`).

Writes ``DIR/LEVER.json`` after each measurement, so a call cut short keeps what it measured.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lever", required=True, help="the row's name, e.g. default, autotune0, unroll4")
    p.add_argument("--out", default=os.environ.get("OUT", "."))
    p.add_argument("--unroll", type=int, default=1, help="steps per iteration of the rollout's scan")
    p.add_argument("--worlds", type=int, default=204)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--chunk", action="store_true", help="also compile the WR²L chunk of hopper's paper preset")
    args = p.parse_args()
    for name in ("unroll", "worlds", "steps", "repeats"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name} = {getattr(args, name)}; allowed: an integer >= 1")

    import jax

    from wr2l_jax.bench.compile_report import run_report
    from wr2l_jax.bench.physics import ThroughputCase, median_seconds, throughput_program

    jax.config.update("jax_enable_compilation_cache", False)
    device = jax.devices()[0]
    path = os.path.join(args.out, f"{args.lever}.json")
    os.makedirs(args.out, exist_ok=True)
    doc = {
        "lever": args.lever,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "unroll": args.unroll,
        "device": f"{device.platform} {device.device_kind}",
        "jax": jax.__version__,
    }

    def write() -> None:
        with open(path, "w") as f:
            json.dump(doc, f, indent=2)
        print(json.dumps(doc), flush=True)

    case = ThroughputCase("hopper", "fast", args.worlds, True, steps=args.steps, unroll=args.unroll)
    fn, fn_args = throughput_program(case)
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*fn_args).compile()
    compile_s = time.perf_counter() - t0
    run_s, _ = median_seconds(compiled, fn_args, args.repeats)
    doc["rollout"] = {
        "worlds": args.worlds,
        "steps": args.steps,
        "compile_s": compile_s,
        "run_s": run_s,
        "ms_per_step": 1e3 * run_s / args.steps,
    }
    write()
    if args.chunk:
        report = run_report("hopper", "paper", programs=("wr2l",))
        row = report["programs"][0]
        doc["wr2l_chunk"] = {k: row[k] for k in ("ops", "lower_s", "compile_s") if k in row}
        write()


if __name__ == "__main__":
    main()
