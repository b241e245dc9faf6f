"""Simulator throughput and solver-profile fidelity of every MJX task (issue: foundation benchmarks).

    python experiments/bench_envs.py [--out DIR] [--quick]

Prints a table and writes ``bench_envs.json``. Throughput: env-steps/s at batch 1,024 / 4,096 / 16,384, one
shared model vs a different φ per world, for each solver profile. Fidelity: returns, episode lengths and the
normalised state deviation of each profile against ``gym`` over 1,000-step episodes of random actions, beside the
chaos floor (``gym`` against itself from initial states moved by 1e-6).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp

from wr2l_jax.bench.physics import (
    ThroughputCase,
    compile_all,
    fidelity_program,
    fidelity_summary,
    throughput_program,
    time_compiled,
)

TASKS = ("hopper", "walker2d", "halfcheetah", "inverted_pendulum")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default=os.environ.get("OUT", "."))
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for a CPU check of the script")
    parser.add_argument("--tasks", nargs="*", default=list(TASKS))
    parser.add_argument("--profiles", nargs="*", default=["gym", "fast", "fastest"])
    parser.add_argument("--fidelity-only", action="store_true", help="skip the throughput grid")
    parser.add_argument("--throughput-only", action="store_true", help="skip the fidelity comparison")
    parser.add_argument("--batches", nargs="*", type=int, default=None, help="default 1024 4096 16384")
    parser.add_argument("--worlds", type=int, default=None, help="fidelity worlds (default 256; --quick 4)")
    parser.add_argument("--horizon", type=int, default=None, help="fidelity steps (default 1000; --quick 20)")
    args = parser.parse_args()
    batches = tuple(args.batches or ((8, 16) if args.quick else (1024, 4096, 16384)))
    worlds = args.worlds or (4 if args.quick else 256)
    horizon = args.horizon or (20 if args.quick else 1000)
    print(f"device: {jax.devices()[0].device_kind}  jax {jax.__version__}", flush=True)

    # Every task under gym and fast; the fastest profile's throughput on hopper only (its fidelity on all).
    cases = [
        ThroughputCase(t, p, b, per)
        for t in args.tasks
        for p in args.profiles
        for b in batches
        for per in (False, True)
        if p != "fastest" or (t == "hopper" and not per)
    ]
    if args.fidelity_only:
        cases = []
    t0 = time.perf_counter()
    compiled = compile_all([throughput_program(c, max(batches)) for c in cases])
    print(f"compiled {len(cases)} throughput programs in {time.perf_counter() - t0:.0f} s", flush=True)
    rows = []
    for case, (fn, fargs, secs) in zip(cases, compiled, strict=True):
        sps = time_compiled(fn, fargs, case)
        rows.append({**case.__dict__, "env_steps_per_s": sps, "compile_s": secs})
        print(
            f"{case.task:18s} {case.profile:8s} {case.batch:6d} {'per-world' if case.per_world_phi else 'shared':9s}"
            f" {sps:12,.0f} env-steps/s",
            flush=True,
        )

    programs = (
        []
        if args.throughput_only
        else [fidelity_program(t, p, worlds, horizon) for t in args.tasks for p in args.profiles]
    )
    fid_compiled = compile_all(programs)
    fidelity = []
    for i, t in enumerate(args.tasks if programs else []):
        outs = {}
        for j, p in enumerate(args.profiles):
            fn, fargs, _ = fid_compiled[i * len(args.profiles) + j]
            outs[p] = jax.device_get(fn(*fargs))
        gym_fn, (key, _), _ = fid_compiled[i * len(args.profiles) + args.profiles.index("gym")]
        floor = jax.device_get(gym_fn(key, jnp.asarray(1e-6)))
        for p in args.profiles:
            if p != "gym":
                fidelity.append({"task": t, "profile": p, **fidelity_summary(outs["gym"], outs[p])})
        fidelity.append({"task": t, "profile": "gym+1e-6 (chaos floor)", **fidelity_summary(outs["gym"], floor)})
    print(f"\nfidelity vs gym (random actions, {worlds} worlds, {horizon} steps)")
    keys = (
        "mean_return_gym",
        "mean_return",
        "mean_abs_return_diff",
        "episode_length_agreement",
        "state_rms_dev_step10",
        "state_rms_dev_step50",
    )
    print(f"{'task':18s} {'profile':24s} " + " ".join(f"{k[:14]:>14s}" for k in keys))
    for r in fidelity:
        print(f"{r['task']:18s} {r['profile']:24s} " + " ".join(f"{r[k]:14.4g}" for k in keys))
    with open(os.path.join(args.out, "bench_envs.json"), "w") as f:
        json.dump(
            {
                "device": jax.devices()[0].device_kind,
                "jax": jax.__version__,
                "throughput": rows,
                "fidelity": fidelity,
                "precision": jnp.zeros(()).dtype.name,
            },
            f,
            indent=2,
        )


if __name__ == "__main__":
    main()
