"""The GPU campaign: named stages, each one device command of at most ~9 minutes, resumable across calls.

    python experiments/campaign.py --list
    python experiments/campaign.py bench ppo-hopper --deadline-s 540 --archive $OUT/campaign.tar.gz
    python experiments/campaign.py bench --resume            # skips stages whose stage.json says "done"
    make campaign STAGES="bench ppo-hopper"

Every stage runs as its own subprocess (so a stage that hangs or runs long is killed at its time limit and the
next still runs) and writes into ``campaign/<stage>/``: its results, ``log.txt`` (stdout and stderr) and
``stage.json`` (status ``done`` / ``failed`` / ``timeout``, exit code, wall-clock, device, command). A stage that
is not done is run again by the next call. Stages compile into ``.xla_cache/`` of the repository (unless
``WR2L_COMPILE_CACHE`` is set), which a warm device machine keeps between calls: a stage cut during its compiles
skips them when the next call on the same machine runs it again. ``--archive`` packs the small results of the
stages run (JSON, Markdown, PNG, logs; no TensorBoard files) and the latest checkpoint of every run this call
trained into one ``.tar.gz``, split into ``.partNN`` files of at most 15 MiB where it is larger (the device
returns no file over 16 MiB, and a result that does not come back is lost: a warm machine keeps only the files git
ignores). Unpack it at the repository root (``python experiments/campaign.py --unpack $FILES/campaign.tar.gz``,
whole or in parts) and commit ``campaign/`` to carry the results (and which stages are done) into the next
session. The checkpoints stay out of git (``.gitignore``): a stage cut short on one machine continues on a fresh
one (or a warm one) when the archive is unpacked here first (the run directories' ``config.json`` and metrics
travel as untracked files) and the next device call carries the run directories whose checkpoints the call wrote
(printed at the end of the call) and runs it with ``--resume``. A later session starts from a fresh clone, which
has no ignored files: to continue a cut stage there, commit its latest checkpoints with ``git add -f`` (the
command is printed with the carry list; a few MB a run) and remove them once the stage is done.

The stages and their budgets are in :data:`STAGES`; ``docs/benchmarks.md`` records what each one measured and the
device discipline: ask the device's ``status`` first, one call per stage group, never retry in a loop.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROOT = os.path.join(REPO, "campaign")
COMPILE_CACHE_ENV = "WR2L_COMPILE_CACHE"  # wr2l_jax.compile_cache.ENV, without importing jax here
COMPILE_CACHE_DIR = os.path.join(REPO, ".xla_cache")
KEEP_SUFFIXES = (".json", ".jsonl", ".md", ".png", ".csv", ".txt", ".npz")
SKIP_DIRS = ("tb",)
CHECKPOINTS = "checkpoints"
# The device returns files of at most 16 MiB (device README, Limits): a larger archive is lost whole, and with it
# every untracked result the call wrote (a warm machine keeps only ignored files). So an archive over this size
# is written as numbered parts, each of which comes back.
ARCHIVE_PART_BYTES = 15 * 2**20


@dataclasses.dataclass(frozen=True)
class Stage:
    """One device command's worth of work.

    Attributes:
      name: the stage's name on the command line and its directory under ``campaign/``.
      commands: argument lists run in order with ``{out}`` replaced by the stage directory; ``python`` is this
        interpreter.
      timeout_s: the stage's wall-clock limit (compile included); the campaign's ``--deadline-s`` may cut it.
      what: one line for ``--list``.
      shared: a directory under the root that several stages fill (``{root}/<shared>`` in the commands), archived
        with each of them.
    """

    name: str
    commands: tuple[tuple[str, ...], ...]
    timeout_s: float
    what: str
    shared: str | None = None


def _ppo_stage(task: str, max_train_s: int) -> Stage:
    return Stage(
        f"ppo-{task}",
        (
            (
                "python",
                "experiments/ppo_learning.py",
                "--tasks",
                task,
                "--seeds",
                "0",
                "1",
                "2",
                "--budget",
                "60000000",
                "--chunks",
                "30",
                "--max-train-s",
                str(max_train_s),
                "--out",
                "{out}",
            ),
        ),
        timeout_s=max_train_s + 300,  # walker2d: import, init and compiles took ~200 s on an H100
        what=f"PPO at φ0 on {task}, 3 seeds vmapped in one program, {max_train_s} s of training, curves",
    )


# The hopper figures' budget on the GPU: 20 outer iterations of the paper preset (13.1M env steps per hopper run,
# the paper preset's 50M would not fit a call), every run of a figure at the same budget.
FIGURE_BUDGET = ("--set", "outer_iterations=20")


def _figure_stages(
    fig: str,
    script: str,
    what: str,
    algos: tuple[str, ...],
    task: tuple[str, ...] = ("--envs", "hopper"),
    wr2l: tuple[str, ...] = (),
    budget: tuple[str, ...] = FIGURE_BUDGET,
    seeds: tuple[str, ...] = ("--seeds", "3"),
    wide: bool = False,
) -> tuple[Stage, ...]:
    """One stage per algorithm of a figure (its seeds vmapped: one compile), all sharing ``{root}/<fig>``: each
    trains and evaluates its own group and rewrites the table and plot with every group complete so far.
    ``task`` names the figure's task as its script takes it; ``wr2l`` are extra arguments of the WR²L stage;
    ``budget`` the ``--set`` arguments that fix every run's budget; ``seeds`` the arguments that choose them.
    ``wide``: every stage's table holds WR²L in both Phase I modes (``--starts 0 6``), and a stage
    ``<fig>-wr2l-wide`` trains the multi-start group (the ``<fig>-wr2l`` stage trains both where neither is done)."""
    count = seeds[seeds.index("--seeds") + 1]
    baselines = [a for a in algos if a != "wr2l"]
    modes = ("--starts", "0", "6") if wide else ()

    def stage(name: str, algo: str, doing: str) -> Stage:
        command = (
            "python",
            f"experiments/{script}",
            "--preset",
            "paper",
            *task,
            *seeds,
            "--algos",
            algo,
            *(wr2l if algo == "wr2l" else ()),
            *modes,
            "--baselines",
            *baselines,
            *budget,
            "--runs",
            f"{{root}}/{fig}/runs",
            "--out",
            f"{{root}}/{fig}",
        )
        what_now = f"{what}: {doing}, {count} seeds, and its evaluation; the table and plot gather every finished group"
        return Stage(name, (command,), timeout_s=540, what=what_now, shared=fig)

    wide_stage = (stage(f"{fig}-wr2l-wide", "wr2l", "wr2l with starts = 6 beside the paper's Phase I"),) if wide else ()
    return (*(stage(f"{fig}-{algo}", algo, algo) for algo in algos), *wide_stage)


STAGES: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage(
            "bench",
            (("wr2l", "bench", "--env", "hopper", "--out", "{out}"),),
            timeout_s=540,  # the WR2L chunk alone compiled for over 3 minutes on an H100: a call of its own
            what="wr2l bench on hopper: raw MJX ceiling, WR2L training and evaluation throughput, CPU pipeline",
        ),
        Stage(
            "bench-envs",
            (
                (
                    "python",
                    "experiments/bench_envs.py",
                    "--throughput-only",
                    "--tasks",
                    "hopper",
                    "walker2d",
                    "halfcheetah",
                    "--profiles",
                    "gym",
                    "fast",
                    "--out",
                    "{out}",
                ),
            ),
            timeout_s=360,
            what="MJX env-steps/s at 1,024 / 4,096 / 16,384 worlds, shared vs per-world φ, gym vs fast profile",
        ),
        Stage(
            "rk4-speed",
            (
                (
                    "python",
                    "experiments/rk4_step_speed.py",
                    "--tasks",
                    "hopper",
                    "walker2d",
                    "--worlds",
                    "4096",
                    "--steps",
                    "100",
                    "--out",
                    "{out}",
                ),
            ),
            timeout_s=300,
            what="mjx.step vs the rolled RK4 step on hopper and walker2d: compile s, StableHLO ops, env-steps/s",
        ),
        Stage(
            "h0",
            (("python", "experiments/h0_compare.py", "--out", "{out}"),),
            timeout_s=420,
            what="H0 exact Gauss-Newton vs zero-order (4,096 samples) on every task's 1d / 2d / high set",
        ),
        _ppo_stage("hopper", 180),
        _ppo_stage("walker2d", 180),
        _ppo_stage("halfcheetah", 180),
        *_figure_stages(
            "fig2",
            "fig2_pendulum.py",
            "inverted_pendulum pole length, every baseline",
            ("wr2l", "ppo", "dr", "epopt", "epopt-traj", "trpo", "rarl", "ddpg", "pr-mdp", "nr-mdp"),
            task=("--env", "inverted_pendulum"),
            wr2l=("--epsilons", "0.01", "0.1", "0.4", "1.5", "6", "25"),
            budget=(),  # the preset's 30 outer iterations (4.9M env steps): the CPU groups' budget, one table
        ),
        *_figure_stages(
            "fig2-fresh",
            "fig2_pendulum.py",
            "inverted_pendulum pole length on 5 fresh seeds (10-14), ε = 0.4 fixed by its reach",
            ("wr2l", "ppo", "dr", "dr-ball", "pr-mdp", "epopt"),
            task=("--env", "inverted_pendulum"),
            wr2l=("--epsilons", "0.4", "--starts", "0", "6"),
            budget=(),
            seeds=("--seeds", "5", "--first-seed", "10"),
        ),
        *_figure_stages(
            "fig3", "fig3_torso_density.py", "hopper 1D (torso density)", ("wr2l", "ppo", "dr", "epopt"), wide=True
        ),
        *_figure_stages(
            "fig4", "fig4_heatmaps.py", "hopper 2D heat maps (two ε)", ("wr2l", "ppo", "dr", "epopt"), wide=True
        ),
        *_figure_stages("fig5", "fig5_random_systems.py", "hopper, 1,000 random high-D systems", ("wr2l", "ppo", "dr")),
        # The other tasks of each figure, after hopper's: WR²L and its closest baselines first (GPU time is scarce).
        *_figure_stages(
            "fig3-walker2d",
            "fig3_torso_density.py",
            "walker2d 1D (torso density)",
            ("wr2l", "ppo", "dr"),
            task=("--envs", "walker2d"),
        ),
        *_figure_stages(
            "fig4-walker2d",
            "fig4_heatmaps.py",
            "walker2d 2D heat maps (two ε)",
            ("wr2l", "ppo"),
            task=("--envs", "walker2d"),
        ),
        *_figure_stages(
            "fig4-halfcheetah",
            "fig4_heatmaps.py",
            "halfcheetah 2D heat maps (two ε)",
            ("wr2l", "ppo"),
            task=("--envs", "halfcheetah"),
        ),
        *_figure_stages(
            "fig5-halfcheetah",
            "fig5_random_systems.py",
            "halfcheetah, 1,000 random high-D systems",
            ("wr2l", "ppo", "dr"),
            task=("--envs", "halfcheetah"),
        ),
    )
}


def _resolve(command: tuple[str, ...], out: str, root: str) -> list[str]:
    words = [w.replace("{out}", out).replace("{root}", root) for w in command]
    if words[0] == "python":
        return [sys.executable, *words[1:]]
    if words[0] == "wr2l":
        return [sys.executable, "-m", "wr2l_jax.cli", *words[1:]]
    return words


def _device() -> str:
    """The accelerator's name as ``nvidia-smi`` reports it, or ``cpu`` (asked without starting JAX here)."""
    try:
        out = subprocess.run(
            ["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True, text=True, timeout=30
        )
        return out.stdout.strip().splitlines()[0] if out.returncode == 0 and out.stdout.strip() else "cpu"
    except (OSError, subprocess.TimeoutExpired):
        return "cpu"


def stage_record(name: str, root: str = ROOT) -> dict:
    """Stage ``name``'s ``stage.json`` (empty where it never ran)."""
    path = os.path.join(root, name, "stage.json")
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        return json.load(f)


def stage_status(name: str, root: str = ROOT) -> str | None:
    return stage_record(name, root).get("status")


def run_stage(stage: Stage, root: str, limit_s: float, device: str, since: float | None = None) -> dict:
    """Run ``stage``'s commands in order within ``limit_s`` seconds; write and return its ``stage.json``. With
    ``since`` (the call's start, ``time.time()``), a stage cut short records under ``carry`` the run directories a
    later call must carry to resume it (:func:`carry_paths`): the record travels in the archive, so ``--list``
    shows them to whoever runs the stage next."""
    out = os.path.join(root, stage.name)
    os.makedirs(out, exist_ok=True)
    record = {
        "stage": stage.name,
        "device": device,
        "started": datetime.datetime.now().isoformat(timespec="seconds"),
        "commands": [],
        "status": "done",
        "limit_s": limit_s,
    }
    # The stage's own limit is sized for one device call; a longer --deadline-s does not lift it, so say which.
    bound = "its own limit" if limit_s >= stage.timeout_s else "what the deadline leaves"
    log_path = os.path.join(out, "log.txt")
    print(f"[campaign] {stage.name}: running, for at most {limit_s:.0f} s ({bound}); log: {log_path}", flush=True)
    t_stage = time.perf_counter()
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "JAX_DEFAULT_MATMUL_PRECISION": "highest"}
    # In the repository (ignored by git) rather than the home directory: a warm device machine keeps the ignored
    # files of the working tree between calls, so a stage cut during its compiles finds them on the next call.
    env.setdefault(COMPILE_CACHE_ENV, COMPILE_CACHE_DIR)
    with open(log_path, "a") as log:
        for command in stage.commands:
            words = _resolve(command, out, root)
            left = limit_s - (time.perf_counter() - t_stage)
            t0 = time.perf_counter()
            log.write(f"$ {' '.join(words)}\n")
            log.flush()
            try:
                code = subprocess.run(
                    words, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, timeout=max(left, 1.0)
                ).returncode
            except subprocess.TimeoutExpired:
                code = None
            record["commands"].append(
                {"command": " ".join(command), "exit_code": code, "wall_s": round(time.perf_counter() - t0, 1)}
            )
            if code != 0:
                record["status"] = "timeout" if code is None else "failed"
                break
    record["wall_s"] = round(time.perf_counter() - t_stage, 1)
    if since is not None and record["status"] != "done" and (carry := carry_paths(stage.name, root, since)):
        record["carry"] = carry
    with open(os.path.join(out, "stage.json"), "w") as f:
        json.dump(record, f, indent=2)
    print(f"[campaign] {stage.name}: {record['status']} in {record['wall_s']:.0f} s", flush=True)
    return record


def _latest_step(checkpoints: str) -> str | None:
    """The newest step folder of an orbax checkpoint directory (its name is the step), or None."""
    steps = [d for d in os.listdir(checkpoints) if d.isdigit() and os.path.isdir(os.path.join(checkpoints, d))]
    return max(steps, key=int) if steps else None


def _stage_folders(names: list[str]) -> list[str]:
    """The folders under the root of the stages ``names``: each stage's own, then the one it shares, once each."""
    return list(dict.fromkeys(f for n in names for f in (n, STAGES[n].shared if n in STAGES else None) if f))


def _newest_mtime(folder: str) -> float:
    return max((os.path.getmtime(os.path.join(d, f)) for d, _, files in os.walk(folder) for f in files), default=0.0)


def _walk_results(root: str, names: list[str]):
    """``os.walk`` over the folders of the stages ``names``, into neither TensorBoard nor checkpoint folders:
    ``(folder, whether it holds a checkpoints folder, its files)``."""
    for name in _stage_folders(names):
        for folder, dirs, files in os.walk(os.path.join(root, name)):
            holds = CHECKPOINTS in dirs
            dirs[:] = [d for d in dirs if d not in SKIP_DIRS + (CHECKPOINTS,)]
            yield folder, holds, files


def written_checkpoints(root: str, names: list[str], since: float) -> list[str]:
    """The latest checkpoint step folders (absolute paths) under the folders of the stages ``names`` that were
    written at or after time ``since`` (``time.time()``): the checkpoints this call made. Older ones (another
    group's finished runs, or what a warm machine kept from an earlier call) already came back with that call."""
    found = []
    for folder, holds, _ in _walk_results(root, names):
        latest = _latest_step(os.path.join(folder, CHECKPOINTS)) if holds else None
        step = latest and os.path.join(folder, CHECKPOINTS, latest)
        if step and _newest_mtime(step) >= since:
            found.append(step)
    return found


def carry_paths(name: str, root: str, since: float) -> list[str]:
    """The run directories of stage ``name`` (relative to the repository) whose checkpoints this call wrote
    (since ``since``): what a device call that resumes the stage on a fresh machine must carry (checkpoints are
    ignored by git, so they travel only when carried). Only those: a shared folder also holds other groups'
    finished runs, whose checkpoints would push the carry past its cap."""
    base = os.path.dirname(root)
    return [
        os.path.relpath(os.path.dirname(os.path.dirname(s)), base) for s in written_checkpoints(root, [name], since)
    ]


def write_archive(path: str, root: str, names: list[str], since: float = 0.0) -> list[str]:
    """The small result files of the stages ``names`` (and the directories they share), and the latest checkpoint
    step written since ``since`` of every run in them, in one ``.tar.gz`` with paths ``campaign/<stage>/...``.
    Over :data:`ARCHIVE_PART_BYTES` it is split into ``<path>.part00``, ``.part01``, … (``path`` itself removed);
    :func:`unpack_archive` reads either. Returns the files written."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    for stale in _archive_parts(path):
        os.remove(stale)
    with tarfile.open(path, "w:gz") as tar:

        def add(full: str) -> None:
            tar.add(full, arcname=os.path.relpath(full, os.path.dirname(root)))

        for step in written_checkpoints(root, names, since):
            add(step)
        for folder, _, files in _walk_results(root, names):
            for file in files:
                if file.endswith(KEEP_SUFFIXES):
                    add(os.path.join(folder, file))
    size = os.path.getsize(path)
    written = [path] if size <= ARCHIVE_PART_BYTES else _split(path)
    print(f"[campaign] wrote {', '.join(written)} ({size / 1e6:.2f} MB)", flush=True)
    return written


def _archive_parts(path: str) -> list[str]:
    folder, base = os.path.split(os.path.abspath(path))
    if not os.path.isdir(folder):
        return []
    return sorted(
        os.path.join(folder, f) for f in os.listdir(folder) if re.fullmatch(re.escape(base) + r"\.part\d+", f)
    )


def _split(path: str) -> list[str]:
    parts = []
    with open(path, "rb") as whole:
        while chunk := whole.read(ARCHIVE_PART_BYTES):
            parts.append(f"{path}.part{len(parts):02d}")
            with open(parts[-1], "wb") as part:
                part.write(chunk)
    os.remove(path)
    return parts


def unpack_archive(path: str, dest: str = REPO) -> None:
    """Extract the archive ``path`` as :func:`write_archive` wrote it (whole, or its ``.partNN`` files beside it)
    into ``dest`` (the repository root)."""
    parts = [path] if os.path.isfile(path) else _archive_parts(path)
    if not parts:
        raise FileNotFoundError(f"no archive {path} and no {path}.partNN files beside it")
    with tempfile.TemporaryFile() as whole:
        for part in parts:
            with open(part, "rb") as f:
                shutil.copyfileobj(f, whole)
        whole.seek(0)
        with tarfile.open(fileobj=whole, mode="r:gz") as tar:
            tar.extractall(dest, filter="data")
    print(f"[campaign] unpacked {len(parts)} file(s) of {path} into {dest}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("stages", nargs="*", help=f"stages to run, in order; allowed: {', '.join(STAGES)}")
    parser.add_argument("--list", action="store_true", help="list the stages and whether each is done")
    parser.add_argument("--resume", action="store_true", help="skip stages whose stage.json says done")
    parser.add_argument(
        "--deadline-s",
        type=float,
        default=540.0,
        help=(
            "wall-clock for all stages of this call together (default 540: a 9-minute call); each stage also stops"
            " at its own limit (--list shows it), which a longer deadline does not lift"
        ),
    )
    parser.add_argument("--archive", default=None, help="write the stages' small results into this .tar.gz")
    parser.add_argument("--root", default=ROOT, help="where stage directories go (default campaign/)")
    parser.add_argument(
        "--unpack",
        metavar="ARCHIVE",
        default=None,
        help="extract a device call's archive (whole, or its .partNN files) at the repository root, and stop",
    )
    args = parser.parse_args(argv)
    if args.unpack:
        unpack_archive(args.unpack)
        return 0
    unknown = [s for s in args.stages if s not in STAGES]
    if unknown:
        parser.error(f"unknown stage(s) {', '.join(unknown)}; allowed: {', '.join(STAGES)}")
    if args.list or not args.stages:
        width = max(map(len, STAGES))
        for s in STAGES.values():
            status = stage_status(s.name, args.root) or "not run"
            carry = stage_record(s.name, args.root).get("carry")
            resume = f"  [resume carrying {json.dumps(carry)}]" if carry else ""
            print(f"{s.name:{width}s} {status:8s} ≤{s.timeout_s:4.0f} s  {s.what}{resume}")
        return 0
    device, t_start, started, ran = _device(), time.perf_counter(), time.time(), []
    print(f"[campaign] device: {device}", flush=True)
    for name in args.stages:
        if args.resume and stage_status(name, args.root) == "done":
            print(f"[campaign] {name}: already done, skipped", flush=True)
            continue
        left = args.deadline_s - (time.perf_counter() - t_start)
        if left < 30:
            print(f"[campaign] {name}: not started, {left:.0f} s left of the deadline", flush=True)
            break
        run_stage(STAGES[name], args.root, min(STAGES[name].timeout_s, left), device, since=started)
        ran.append(name)
        if args.archive:  # after every stage, so a call cut off still returns what finished
            write_archive(args.archive, args.root, ran, since=started)
    for name in ran:
        if folders := stage_record(name, args.root).get("carry"):
            print(
                f"[campaign] {name} continues from its checkpoints: unpack the archive here (campaign.py --unpack"
                f" ARCHIVE), then run it with --resume, carrying {json.dumps(folders)}; for a later session, commit"
                f" them: git add -f {' '.join(os.path.join(f, CHECKPOINTS) for f in folders)}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
