"""A paper figure assembled over two calls, as the GPU campaign runs it: each call trains and evaluates one
algorithm (``--algos``), the table gathers every finished group, and evaluations are cached in the run
directories so the second call re-evaluates nothing; ``--as-they-stand`` evaluates what exists and says how far
it trained."""

import os
import shutil
import subprocess
import sys

from wr2l_jax.train.config import preset

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def figure_argv(tmp_path, algo: str, baselines: str = "ppo", *extra: str) -> list[str]:
    """fig2's command line (from the repository root) for a one-seed cart-pole smoke figure in ``tmp_path``."""
    return [
        "experiments/fig2_pendulum.py",
        "--preset",
        "smoke",
        "--env",
        "cartpole",
        "--seeds",
        "1",
        "--algos",
        algo,
        "--baselines",
        baselines,
        "--set",
        "outer_iterations=2",
        "--runs",
        str(tmp_path / "runs"),
        "--out",
        str(tmp_path),
        *extra,
    ]


def _figure(tmp_path, algo: str, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, *figure_argv(tmp_path, algo, "ppo", *extra)]
    proc = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_a_figure_split_over_two_calls_gathers_both_groups(tmp_path):
    first = _figure(tmp_path, "wr2l")
    assert "not in this table (runs missing): ppo" in first.stderr
    table = (tmp_path / "fig2_cartpole.md").read_text()
    assert "| wr2l ε = 0.01 | 1 |" in table and "| ppo |" not in table
    assert "`outer_iterations=2`" in table  # the changed budget is stated
    assert "## Where each WR²L run's adversary went" in table and "| wr2l ε = 0.01 seed 0 | 2 |" in table
    second = _figure(tmp_path, "ppo")
    table = (tmp_path / "fig2_cartpole.md").read_text()
    assert "| wr2l ε = 0.01 | 1 |" in table and "| ppo | 1 |" in table
    rows = _rows(table)
    assert "wr2l ε=0.01 seed 0" not in second.stderr  # its returns came from the cache, not a new evaluation
    runs = sorted(os.listdir(tmp_path / "runs"))
    assert len(runs) == 2 and all("-set" in r for r in runs)
    for run in runs:
        assert len(os.listdir(tmp_path / "runs" / run / "evaluations")) == 1
    # Evaluated as they stand: nothing trains, the note names how far each group got.
    third = _figure(tmp_path, "wr2l", "--as-they-stand")
    assert "training" not in third.stderr.lower()
    table = (tmp_path / "fig2_cartpole.md").read_text()
    assert "at their latest checkpoint (outer iterations): wr2l ε = 0.01 2 of 2; ppo 2 of 2." in table
    # Runs that came back from another machine without their checkpoints enter the table from their caches.
    for run in runs:
        shutil.rmtree(tmp_path / "runs" / run / "checkpoints")
    fourth = _figure(tmp_path, "ppo")
    assert "training" not in fourth.stderr.lower() and "seed 0" not in fourth.stderr
    assert _rows((tmp_path / "fig2_cartpole.md").read_text()) == rows


def _rows(table: str) -> list[str]:
    return [line for line in table.splitlines() if line.startswith(("| wr2l ε", "| ppo |"))]


def test_a_learner_setting_changes_only_the_runs_whose_learner_has_it():
    """``--set learner.warmup_iterations=3`` renames and changes EPOpt-traj's runs; WR²L's (PPO, no such setting)
    keep the name the other settings give them."""
    sys.path.insert(0, os.path.join(REPO, "experiments"))
    import common

    def setup(*overrides):
        return common.Setup(
            "paper", (0,), "runs", "out", common.EVAL_SIZES["paper"], overrides=tuple(sorted(overrides))
        )

    budget, warmup = ("outer_iterations", "2"), ("learner.warmup_iterations", "3")
    both, budget_only = setup(warmup, budget), setup(budget)
    epopt, wr2l = preset("cartpole", "paper", algo="epopt-traj"), preset("cartpole", "paper", algo="wr2l")
    assert common.applied_overrides(both, epopt) == (warmup, budget)
    assert common.applied_overrides(both, wr2l) == (budget,)
    names = {
        (s, c.algo): common.run_path(s, c, common.applied_overrides(s, c))
        for s in (both, budget_only)
        for c in (epopt, wr2l)
    }
    assert names[(both, "wr2l")] == names[(budget_only, "wr2l")]
    assert names[(both, "epopt-traj")] != names[(budget_only, "epopt-traj")]


def test_fresh_seeds_and_phase_one_modes_are_groups_of_their_own(tmp_path):
    """``--first-seed 10 --seeds 5`` trains seeds 10–14; ``--starts 0 6`` makes two WR²L groups (the paper's Phase I
    and the multi-start one) whose runs live apart, while the preset's own mode keeps its old run name."""
    sys.path.insert(0, os.path.join(REPO, "experiments"))
    import dataclasses

    import common

    p = common.parser("test")
    args = p.parse_args(
        ["--preset", "paper", "--seeds", "5", "--first-seed", "10", "--starts", "0", "6", "--runs", str(tmp_path)]
        + ["--out", str(tmp_path)]
    )
    s = common.setup(args)
    assert s.seeds == (10, 11, 12, 13, 14) and s.starts == (0, 6)
    base = dataclasses.replace(preset("inverted_pendulum", "paper", algo="wr2l"), seed=10)
    multi = dataclasses.replace(base, wr2l=dataclasses.replace(base.wr2l, starts=6))
    from_phi0 = dataclasses.replace(base, wr2l=dataclasses.replace(base.wr2l, start="phi0"))
    names = [os.path.basename(common.run_path(s, c)) for c in (base, multi, from_phi0)]
    assert names == [
        "inverted_pendulum-1d-wr2l-eps0.4-paper-seed10",
        "inverted_pendulum-1d-wr2l-eps0.4-starts6-paper-seed10",
        "inverted_pendulum-1d-wr2l-eps0.4-phi0start-paper-seed10",
    ]
    labels = [common.wr2l_label("inverted_pendulum", "paper", None, k) for k in (None, 0, 6)]
    assert labels == ["wr2l ε = 0.4", "wr2l ε = 0.4 starts = 0", "wr2l ε = 0.4 starts = 6"]
    for bad in (["--first-seed", "-1"], ["--starts", "-2"]):
        try:
            common.setup(p.parse_args(["--runs", str(tmp_path), "--out", str(tmp_path), *bad]))
        except SystemExit as stop:
            assert bad[1] in str(stop) and "allowed" in str(stop)
        else:
            raise AssertionError(f"{bad} was accepted")


def test_the_test_size_can_be_set_apart_from_the_preset(tmp_path):
    """``--eval-size 8 4 400`` replaces the preset's sweep points, episodes and step cap and nothing else of it."""
    sys.path.insert(0, os.path.join(REPO, "experiments"))
    import common

    p = common.parser("test")
    where = ["--runs", str(tmp_path), "--out", str(tmp_path)]
    s = common.setup(p.parse_args(["--preset", "paper", "--eval-size", "8", "4", "400", *where]))
    paper = common.EVAL_SIZES["paper"]
    assert (s.size.points, s.size.episodes, s.size.max_steps, s.size.random) == (8, 4, 400, paper.random)
    assert common.setup(p.parse_args(["--preset", "paper", *where])).size == paper
    try:
        common.setup(p.parse_args(["--eval-size", "8", "0", "400", *where]))
    except SystemExit as stop:
        assert "--eval-size = 8 0 400" in str(stop) and "allowed" in str(stop)
    else:
        raise AssertionError("--eval-size 8 0 400 was accepted")


def test_groups_are_labelled_with_the_setting_their_runs_have(tmp_path):
    """``--set wr2l.epsilon=0.003`` trains WR²L and DR over the ball at 0.003: their rows say 0.003, not the
    preset's ε (nothing is trained here: ``--algos`` names no algorithm)."""
    sys.path.insert(0, os.path.join(REPO, "experiments"))
    import common

    from wr2l_jax.evaluation.figures import baseline_groups, wr2l_groups

    p = common.parser("test")
    args = ["--set", "wr2l.epsilon=0.003", "--baselines", "dr-ball", "--algos", "--runs", str(tmp_path)]
    s = common.setup(p.parse_args([*args, "--out", str(tmp_path)]))
    assert list(wr2l_groups(s, "cartpole", "1d")) == ["wr2l ε = 0.003"]
    assert list(baseline_groups(s, "cartpole", "1d")) == ["dr-ball ε=0.003"]
    assert list(wr2l_groups(s, "cartpole", "1d", (0.05,))) == ["wr2l ε = 0.05"]


def test_the_figure_runs_are_named_by_the_package():
    """Run naming lives in :mod:`wr2l_jax.evaluation.figures`: seed and ε are in the name, under the runs root."""
    import dataclasses

    from wr2l_jax.evaluation.figures import EVAL_SIZES, Setup, run_path

    s = Setup("smoke", (0, 1), "/runs", "/out", EVAL_SIZES["smoke"])
    config = preset("cartpole", "smoke")
    names = {run_path(s, dataclasses.replace(config, seed=seed)) for seed in (0, 1)}
    wider = dataclasses.replace(config, wr2l=dataclasses.replace(config.wr2l, epsilon=0.5))
    assert len(names | {run_path(s, wider)}) == 3
    assert all(n.startswith("/runs/cartpole-") and n.endswith(("-smoke-seed0", "-smoke-seed1")) for n in names)


def test_as_they_stand_leaves_out_a_run_with_only_inits_checkpoint(tmp_path):
    import jax

    from wr2l_jax.evaluation.figures import EVAL_SIZES, Setup, ensure_runs, run_path
    from wr2l_jax.train.run_dir import RunDir
    from wr2l_jax.train.trainer import make_train

    s = Setup("smoke", (0,), str(tmp_path / "runs"), str(tmp_path), EVAL_SIZES["smoke"], as_they_stand=True)
    config = preset("cartpole", "smoke", algo="ppo")
    run = RunDir(run_path(s, config))
    state = jax.jit(make_train(config).init)(jax.random.PRNGKey(0))
    run.save_checkpoint(state)  # outer iteration 0: what init saves before the chunk compiles
    assert ensure_runs(s, "cartpole", "ppo", [0]) == {None: None}
    run.save_checkpoint(state.replace(outer=state.outer + 1))
    assert ensure_runs(s, "cartpole", "ppo", [0]) == {None: [run.path]}


def test_the_notes_say_episode_or_episodes_as_the_test_has():
    from wr2l_jax.evaluation.figures import EvalSize, episodes_note

    one = EvalSize(episodes=1, max_steps=400, points=5, random=1000)
    assert episodes_note(one) == "1 episode of at most 400 steps per system"
    assert episodes_note(EvalSize(20, 1000, 28, 1000), 500) == "20 episodes of at most 500 steps per system"
