"""The WR²L trainer end to end on CPU-sized configurations: files, determinism, resume after kill -9, errors."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import textwrap

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax import algorithm_table
from wr2l_jax.algorithm_table import AlgorithmEntry
from wr2l_jax.baselines.cvar import num_selected, worst_fraction
from wr2l_jax.episodes import episode_returns
from wr2l_jax.train.algorithms import Algorithm, Worlds
from wr2l_jax.train.config import RandomizationConfig, TrainConfig, WR2LConfig, preset
from wr2l_jax.train.randomization import sample_systems
from wr2l_jax.train.run import restore_checkpoint, train_run, train_runs
from wr2l_jax.train.state import iteration_keys
from wr2l_jax.train.trainer import make_train

CARTPOLE = preset("cartpole", "smoke", outer_iterations=6, chunk=1)


def _final_state(run_dir: str, trainer):
    return restore_checkpoint(run_dir, jax.eval_shape(trainer.init, jax.random.PRNGKey(0)))


@pytest.fixture(scope="module")
def cartpole_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("runs") / "cartpole")
    return out, train_run(CARTPOLE, out, progress=False)


def test_cartpole_run_writes_its_directory(cartpole_run):
    out, summary = cartpole_run
    for name in ("config.json", "metrics.jsonl", "summary.json", "curves.png", "phi.png", "tb", "checkpoints"):
        assert os.path.exists(os.path.join(out, name)), name
    with open(os.path.join(out, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    assert [r["outer"] for r in rows] == list(range(1, 7))
    assert summary["env_steps"] == 6 * CARTPOLE.env_steps_per_outer
    assert set(summary["worst_case_phi"]) == {"pole.length"}
    # The worst case stays inside the ball (second-order model, with the adversary's tolerance).
    assert all(r["wasserstein_model"] <= CARTPOLE.wr2l.epsilon * (1 + 1e-4) + 1e-7 for r in rows)
    with open(os.path.join(out, "config.json")) as f:
        assert TrainConfig.from_json(json.load(f)) == CARTPOLE


def test_chunk_does_not_retrace_and_seed_is_deterministic():
    trainer = make_train(dataclasses.replace(CARTPOLE, chunk=2))
    chunk = jax.jit(chex.assert_max_traces(trainer.train_chunk, n=1))
    chex.clear_trace_counter()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(3))
    runs = []
    for _ in range(2):
        s = state
        for _ in range(3):
            s, _ = chunk(s)
        runs.append(s)
    chex.assert_trees_all_equal(runs[0].learner.params, runs[1].learner.params)
    np.testing.assert_array_equal(runs[0].x, runs[1].x)


def test_fused_train_equals_chunks_and_vmaps_over_epsilon():
    config = dataclasses.replace(CARTPOLE, outer_iterations=2, chunk=1)
    trainer = make_train(config)
    fused, _ = jax.jit(trainer.train)(jax.random.PRNGKey(0))
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    chunk = jax.jit(trainer.train_chunk)
    state, _ = chunk(state)
    state, _ = chunk(state)
    chex.assert_trees_all_close(fused.learner.params, state.learner.params, rtol=1e-5, atol=1e-6)
    states, metrics = jax.jit(jax.vmap(trainer.train, in_axes=(None, 0)))(
        jax.random.PRNGKey(0), np.array([0.0, 0.05], np.float32)
    )
    assert metrics["wasserstein_model"].shape == (2, 2)
    np.testing.assert_allclose(metrics["phi_distance"][0], 0.0, atol=1e-6)  # ε = 0 pins φ at φ0


def test_the_measured_w_holds_the_worst_case_in_the_ball_the_quadratic_model_alone_leaves():
    """Cart-pole, pole length, ε = 0.1: the model ½xᵀH0x admits poles whose W measured on the bucket is many times
    ε (W grows like 1/length²); held to the measured W, every outer iteration's worst case has W ≤ ε."""

    def measured_w(constraint):
        wr2l = dataclasses.replace(CARTPOLE.wr2l, epsilon=0.1, constraint=constraint)
        trainer = make_train(dataclasses.replace(CARTPOLE, outer_iterations=2, chunk=1, wr2l=wr2l))
        state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0))
        # The metric (the measured W Phase I was held to, evaluated at its result) is W of the final worst case.
        w_last = jax.jit(lambda s: trainer.wasserstein(s.bucket)(s.x))(state)
        np.testing.assert_allclose(metrics["wasserstein_measured"][-1], w_last, rtol=1e-6)
        return np.asarray(metrics["wasserstein_measured"]), np.asarray(metrics["phi_distance"])

    model_w, _ = measured_w("model")
    assert model_w.max() > 2 * 0.1  # the premise: the model alone leaves the ball
    held_w, moved = measured_w("measured")
    assert np.all(held_w <= 0.1 * (1 + 1e-4)), held_w
    assert np.all(moved > 0.0)  # it still moves: the constraint shortens steps, it does not pin φ0


def test_wr2l_takes_the_return_at_phi0_and_on_the_probe_set_from_phase_ones_first_batch():
    trainer = make_train(dataclasses.replace(CARTPOLE, outer_iterations=1, chunk=1))
    state = jax.jit(trainer.init)(jax.random.PRNGKey(1))
    _, metrics = jax.jit(trainer.outer_iteration)(state)
    key = iteration_keys(state).nominal
    # The policy before Phase II, at φ0, by the trainer's own (separate) rollout of it.
    np.testing.assert_allclose(
        metrics["return_nominal"], jax.jit(trainer.nominal_return)(state.learner, key), rtol=1e-5
    )
    on_probes = jax.jit(jax.vmap(trainer.objective(state.learner), in_axes=(0, None)))(state.probes, key)
    np.testing.assert_allclose(metrics["return_probes_min"], np.min(on_probes), rtol=1e-5)
    assert int(metrics["probes_argmin"]) == int(np.argmin(on_probes))
    # The probe set: the center, then the semi-axis ends held to the measured ball.
    np.testing.assert_array_equal(state.probes[0], np.zeros(1))
    w = jax.jit(jax.vmap(trainer.wasserstein(state.bucket)))(state.probes)
    assert np.all(np.asarray(w) <= float(state.epsilon) * (1 + 1e-5)), w
    assert state.probes.shape == (3, 1) and float(state.probes[1, 0]) * float(state.probes[2, 0]) < 0.0
    # Phase I's env steps: one survey pass, then two passes per iteration, each on the same lanes and each as long
    # as its longest episode (tests/test_passes.py); the return at φ0 is the first pass's first lanes.
    steps, lanes = int(metrics["adversary_env_steps"]), trainer.adversary_lanes
    full_length = (1 + 2 * CARTPOLE.wr2l.adversary_iterations) * trainer.adversary_steps_per_evaluation
    assert steps % lanes == 0 and 0 < steps <= full_length
    first_pass, episodes = divmod(int(metrics["evaluation_env_steps"]), CARTPOLE.wr2l.episodes)
    assert episodes == 0 and 0 < first_pass <= CARTPOLE.wr2l.episode_steps and first_pass * lanes <= steps


def test_phase_one_from_phi0_with_starts_stays_in_the_measured_ball():
    wr2l = dataclasses.replace(CARTPOLE.wr2l, epsilon=0.1, start="phi0", starts=4)
    trainer = make_train(dataclasses.replace(CARTPOLE, outer_iterations=2, chunk=1, wr2l=wr2l))
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0))
    assert np.all(np.asarray(metrics["wasserstein_measured"]) <= 0.1 * (1 + 1e-4))
    assert np.all(np.asarray(metrics["phi_distance"]) > 0.0)


_KILLER = textwrap.dedent(
    """
    import os, signal, sys
    import orbax.checkpoint as ocp
    from wr2l_jax.train.config import preset
    from wr2l_jax.train.run import train_run
    save = ocp.CheckpointManager.save
    def save_then_die(self, step, *args, **kwargs):
        out = save(self, step, *args, **kwargs)
        self.wait_until_finished()
        if step == int(sys.argv[2]):
            os.kill(os.getpid(), signal.SIGKILL)
        return out
    ocp.CheckpointManager.save = save_then_die
    train_run(preset("cartpole", "smoke", outer_iterations=6, chunk=1), sys.argv[1], progress=False)
    """
)


@pytest.mark.parametrize("killed_at", [0, 3], ids=["after-init-before-the-chunk-compiles", "mid-run"])
def test_resume_after_kill_equals_uninterrupted_run(cartpole_run, tmp_path, capsys, killed_at):
    out = str(tmp_path / "killed")
    proc = subprocess.run(
        [sys.executable, "-c", _KILLER, out, str(killed_at)], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == -9, proc.stderr[-2000:]
    assert not os.path.exists(os.path.join(out, "summary.json"))
    summary = train_run(CARTPOLE, out, resume=True, progress=True)
    err = capsys.readouterr().err
    assert f"resuming {out} at outer iteration {killed_at} of 6" in err, err
    assert "collecting the bucket" not in err, err  # init's checkpoint spares its bucket and H0
    assert summary["outer_iterations"] == 6
    trainer = make_train(CARTPOLE)
    resumed, uninterrupted = _final_state(out, trainer), _final_state(cartpole_run[0], trainer)
    chex.assert_trees_all_equal(resumed.learner.params, uninterrupted.learner.params)
    np.testing.assert_array_equal(resumed.x, uninterrupted.x)
    with open(os.path.join(out, "metrics.jsonl")) as f:
        assert [json.loads(line)["outer"] for line in f] == list(range(1, 7))


@pytest.mark.parametrize("envs, steps, in_loop", [(4, 4, True), (16, 16, False)])
def test_inits_bucket_is_the_one_collect_bucket_draws_from_its_bucket_key(envs, steps, in_loop):
    """init collects its bucket in the passes of H0's loop (wr2l_jax.initial_ball) where that pays, else by a
    rollout of its own; the ball check its held-out bucket with ``collect_bucket``: one rule, so init's bucket is
    ``collect_bucket(bucket_key(key))`` either way."""
    wr2l = dataclasses.replace(CARTPOLE.wr2l, bucket_envs=envs, bucket_steps=steps)
    trainer = make_train(dataclasses.replace(CARTPOLE, wr2l=wr2l))
    assert trainer.ball_in_one_loop and trainer.bucket_in_loop == in_loop
    key = jax.random.PRNGKey(3)
    state = jax.jit(trainer.init)(key)
    bucket = jax.jit(trainer.collect_bucket)(trainer.bucket_key(key))
    assert state.bucket.actions.shape[0] == trainer.bucket_pairs
    for got, want in zip(jax.tree.leaves(state.bucket), jax.tree.leaves(bucket), strict=True):
        np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float), rtol=1e-5, atol=1e-6)


def test_hopper_preset_starts_at_the_papers_reference():
    config = preset("hopper", "smoke")
    assert dict(config.phi0) == {"torso.density": 1750.0}  # the paper's; the other parameters at the model's
    assert config.parameterization().names == ("torso.density", "ground.friction")


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: WR2LConfig(epsilon=-0.1), r"epsilon = -0.1; allowed: a finite float >= 0"),
        (lambda: WR2LConfig(sigma=0.0), r"sigma = 0.0; allowed: a finite float > 0"),
        (lambda: WR2LConfig(grad_samples=3), r"grad_samples = 3; allowed: an even integer"),
        (lambda: preset("cartpole", "smoke", outer_iterations=5, chunk=2), "not divisible by chunk"),
        (lambda: preset("hopper", "smoke", params=("torso.density", "tail.density")), "unknown parameter 'tail"),
        (lambda: preset("hopper", "smoke", params="3d"), "unknown parameter set '3d'"),
        (lambda: preset("hopper", "smoke", phi0={"torso.density": -1.0}), "outside its physical bounds"),
        (lambda: preset("hopper", "turbo"), "preset = 'turbo'; allowed: paper, smoke"),
        (lambda: preset("hopper", "smoke", algo="sac"), "algo = 'sac'; allowed: wr2l, ppo, dr, epopt"),
        (lambda: RandomizationConfig(half_width=0.0), r"half_width = 0.0; allowed: a finite float > 0"),
        (lambda: RandomizationConfig(half_width=float("nan")), r"half_width = nan; allowed"),
        (lambda: RandomizationConfig(fraction=1.5), r"fraction = 1.5; allowed: a float in \(0, 1\]"),
        (lambda: RandomizationConfig(candidates=0), r"candidates = 0; allowed: an integer >= 1"),
        (lambda: preset("humanoid", "smoke"), "env = 'humanoid'"),
    ],
)
def test_config_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_existing_run_needs_resume(cartpole_run):
    with pytest.raises(ValueError, match="already holds a run; pass --resume"):
        train_run(CARTPOLE, cartpole_run[0], progress=False)


def test_checkpoints_without_their_config_are_refused_by_name(cartpole_run, tmp_path):
    """A run directory's checkpoints that travelled without its config.json (a device call that carried only the
    ignored files) are neither overwritten nor mistaken for a finished run."""
    copied = tmp_path / "copied"
    shutil.copytree(os.path.join(cartpole_run[0], "checkpoints"), copied / "checkpoints")
    with pytest.raises(ValueError, match="holds checkpoints but no config.json"):
        train_run(CARTPOLE, str(copied), progress=False)
    assert not (copied / "config.json").exists()


def test_domain_randomisation_draws_a_system_per_episode_inside_its_box():
    """A reset draws x from the box φ0·(1 ± r) (clipped into the bounds); the step runs under apply(base, x)."""
    r = 0.4
    trainer = make_train(
        preset("cartpole", "smoke", algo="dr", params="2d", randomization=RandomizationConfig(half_width=r))
    )
    task, base = trainer.learner.task, trainer.task
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    states = jax.jit(jax.vmap(task.reset, in_axes=(None, 0)))(task.base_model, keys)
    xs = np.asarray(states.physics.x)
    assert np.all(np.abs(xs) <= r + 1e-6) and len(np.unique(xs[:, 0])) == 64  # independent draws per episode
    action = jnp.full((64, 1), 0.3)
    stepped = jax.jit(jax.vmap(task.step, in_axes=(None, 0, 0)))(task.base_model, states, action)
    np.testing.assert_array_equal(stepped.physics.x, xs)  # the episode keeps its system
    for i in (0, 17):
        own = trainer.model_at(jnp.asarray(xs[i]))
        one = jax.tree.map(lambda leaf, i=i: leaf[i], states)
        inner = one.replace(physics=one.physics.physics)
        expected = base.step(own, inner, action[i])
        np.testing.assert_allclose(stepped.obs[i], expected.obs, rtol=1e-6)


def test_a_dr_world_keeps_its_system_until_its_episode_ends():
    """Across PPO iterations and outer iterations: a world's system changes only where its episode ended."""
    smoke = preset("cartpole", "smoke")
    short = dataclasses.replace(
        smoke.ppo, static=dataclasses.replace(smoke.ppo.static, num_steps=4, num_minibatches=2, num_envs=16)
    )
    config = preset("cartpole", "smoke", algo="dr", outer_iterations=6, chunk=1, ppo_iterations=1, ppo=short)
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    chunk = jax.jit(trainer.train_chunk)
    seen_continued = seen_new = 0
    for _ in range(config.outer_iterations):
        before = state.learner.rollout
        state, metrics = chunk(state)
        after = state.learner.rollout
        continued = np.asarray(after.episode_length) == np.asarray(before.episode_length) + 4
        x0, x1 = np.asarray(before.env.physics.x), np.asarray(after.env.physics.x)
        np.testing.assert_array_equal(x1[continued], x0[continued])
        assert np.all(x1[~continued] != x0[~continued])  # a new episode drew a new system
        seen_continued, seen_new = seen_continued + continued.sum(), seen_new + (~continued).sum()
    assert seen_continued > 0 and seen_new > 0
    np.testing.assert_array_equal(state.x, 0.0)
    assert np.isnan(metrics["return_worst"]).all() and "adversary_env_steps" not in metrics


def test_domain_randomisation_on_an_mjx_task_trains_checkpoints_and_restores(tmp_path):
    """``algo="dr"`` on the pendulum (MJX, the smallest MJX program) end to end through the host loop: Phase I
    skipped, φ stays at φ0, every world under its own pole length; the state has zero-size leaves (``act``) that
    a checkpoint must survive."""
    config = preset("inverted_pendulum", "smoke", algo="dr", outer_iterations=1, chunk=1)
    summary = train_run(config, str(tmp_path / "pendulum"), progress=False)
    assert summary["outer_iterations"] == 1 and summary["env_steps"] == config.env_steps_per_outer
    assert np.isfinite(summary["return_nominal"])
    assert summary["worst_case_phi"] == pytest.approx(summary["phi0"], rel=1e-5)
    state = _final_state(str(tmp_path / "pendulum"), make_train(config))
    assert int(state.outer) == 1 and state.learner.rollout.env.physics.physics.act.size == 0
    np.testing.assert_array_equal(state.x, 0.0)
    xs = np.asarray(state.learner.rollout.env.physics.x)
    assert xs.shape == (config.ppo.static.num_envs, 1) and np.ptp(xs[:, 0]) > 0


def test_worst_fraction_picks_the_lowest_scores():
    scores = jnp.array([5.0, 1.0, 3.0, 0.0, 4.0])
    np.testing.assert_array_equal(worst_fraction(scores, 0.4), [3, 1])
    assert [num_selected(f, 64) for f in (0.1, 1e-6, 0.5, 1.0)] == [7, 1, 32, 64]


@pytest.mark.parametrize("distribution", ["uniform", "truncated_normal"])
def test_source_distributions_stay_inside_the_box_and_the_physical_bounds(distribution):
    trainer = make_train(preset("cartpole", "smoke", algo="dr", params="2d"))
    xs = np.asarray(sample_systems(jax.random.PRNGKey(0), 4096, trainer.coords, 2.0, distribution))
    low, high = np.asarray(trainer.coords.x_low), np.asarray(trainer.coords.x_high)
    assert np.all(xs >= np.maximum(-2.0, low) - 1e-6) and np.all(xs <= np.minimum(2.0, high) + 1e-6)
    assert xs[:, 0].min() == pytest.approx(low[0])  # pole length 0.05 m: the box reaches past it, so it is clipped
    # Inside both bounds (x ≥ −0.95) nothing is clipped: uniform on ±r has std r/√3, N(0, (r/2)²) cut at ±r 0.44·r.
    inner = np.asarray(sample_systems(jax.random.PRNGKey(1), 4096, trainer.coords, 0.9, distribution))
    expected = 0.9 / np.sqrt(3) if distribution == "uniform" else 0.880 * 0.9 / 2
    np.testing.assert_allclose(np.std(inner, axis=0), expected, rtol=0.05)


def test_epopt_scores_candidates_like_single_episodes_and_trains_on_the_worst():
    config = preset(
        "cartpole",
        "smoke",
        algo="epopt",
        params="1d",
        outer_iterations=2,
        chunk=2,
        randomization=RandomizationConfig(half_width=0.9, fraction=0.25, candidates=8),
    )
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(7)
    worlds = jax.jit(lambda s, k: trainer.algorithm.worlds(trainer.context, s, k))(state, key)
    # Each candidate scored on its own, through the task's own model and whole episodes, with the shared key.
    k_draw, k_score = jax.random.split(key)
    candidates = np.asarray(trainer.learner.task.draw_many(k_draw, 8))
    act = trainer.learner.act_fn(state.learner, False)
    wr2l = config.wr2l
    expected = [
        np.mean(
            episode_returns(
                trainer.task,
                trainer.model_at(jnp.asarray(x)),
                act,
                k_score,
                num_episodes=wr2l.episodes,
                max_steps=wr2l.episode_steps,
            )
        )
        for x in candidates
    ]
    worst = np.argsort(expected, kind="stable")[:2]
    np.testing.assert_allclose(np.sort(np.asarray(worlds.model.pool)[:, 0]), np.sort(candidates[worst, 0]), rtol=1e-6)
    np.testing.assert_allclose(worlds.worst_return, min(expected), rtol=1e-5)
    np.testing.assert_allclose(worlds.metrics["epopt_cvar"], np.mean(np.asarray(expected)[worst]), rtol=1e-5)

    state, metrics = jax.jit(trainer.train_chunk)(state)
    assert int(state.learner.env_steps) == 2 * config.env_steps_per_outer
    np.testing.assert_array_equal(metrics["adversary_env_steps"], 8 * wr2l.episodes * wr2l.episode_steps)
    assert np.all(metrics["epopt_cvar"] >= metrics["return_worst"]) and np.isfinite(metrics["policy_loss"]).all()


def test_runs_trained_together_equal_runs_trained_alone(cartpole_run, tmp_path):
    """Seeds and ε vmapped in one program give each run what it gets alone, in its own directory."""
    other = dataclasses.replace(CARTPOLE, seed=1, wr2l=dataclasses.replace(CARTPOLE.wr2l, epsilon=0.05))
    dirs = [str(tmp_path / "a"), str(tmp_path / "b")]
    summaries = train_runs([CARTPOLE, other], dirs, progress=False)
    alone = train_run(other, str(tmp_path / "b-alone"), progress=False)
    assert [s["trained_together"] for s in summaries] == [2, 2] and summaries[1]["epsilon"] == pytest.approx(0.05)
    trainer = make_train(CARTPOLE)
    for together, single in ((dirs[0], cartpole_run[0]), (dirs[1], str(tmp_path / "b-alone"))):
        a, b = _final_state(together, trainer), _final_state(single, trainer)
        chex.assert_trees_all_close(a.learner.params, b.learner.params, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-4, atol=1e-6)
    assert summaries[1]["worst_case_phi"] == pytest.approx(alone["worst_case_phi"], rel=1e-4)
    assert set(summaries[0]["ball_reach"]) == {"pole.length"}
    with pytest.raises(ValueError, match="differ only in seed and wr2l.epsilon"):
        train_runs(
            [CARTPOLE, dataclasses.replace(CARTPOLE, algo="ppo")],
            [str(tmp_path / "c"), str(tmp_path / "d")],
            progress=False,
        )


def _shorter_pole(context, state, key):
    x = jnp.full_like(state.x, -0.2)
    return Worlds(
        model=context.model_at(x),
        x=x,
        worst_return=jnp.asarray(jnp.nan),
        metrics={"adversary_env_steps": jnp.asarray(0, jnp.int32)},
    )


# What ``shorter`` does: PPO at 0.8 × the pole (registered by the test below).
SHORTER = Algorithm(_shorter_pole)


def test_a_registered_algorithm_trains_through_the_same_trainer():
    """One new table entry is a whole baseline: the config accepts its name and the trainer runs it."""
    entry = algorithm_table.register(AlgorithmEntry("shorter", f"{__name__}:SHORTER", "PPO at 0.8 × the pole"))
    try:
        config = preset("cartpole", "smoke", algo="shorter", outer_iterations=2, chunk=2)
        _, metrics = jax.jit(make_train(config))(jax.random.PRNGKey(0))
        np.testing.assert_allclose(np.asarray(metrics["phi"])[:, 0], 0.8, rtol=1e-6)
        assert int(metrics["env_steps"][-1]) == 2 * config.env_steps_per_outer
    finally:
        del algorithm_table.ENTRIES[entry.name]
    with pytest.raises(ValueError, match="algo = 'shorter'; allowed: wr2l, ppo, dr, epopt"):
        preset("cartpole", "smoke", algo="shorter")
