"""The paper's other baselines on the same machinery as PPO: DDPG, the action-robust PR-/NR-MDP (AR-DDPG), TRPO,
RARL and EPOpt's trajectory-level CVaR. Each learner is a :class:`wr2l_jax.learner.Learner`, as
:class:`wr2l_jax.ppo.train.PPO` is: ``init(key, model, hyper=None)``, ``iteration(state, model, key)``,
``run(state, model, key, num_iterations)`` (one ``lax.scan``), ``act_fn(state, deterministic=True)`` (the test-time
policy: no adversary) and ``evaluate(state, model, key, num_episodes)``, all pure and jittable with the model an
argument; ``make_<algo>(config, task, model_axes=None)`` in each learner's module builds one,
:mod:`~wr2l_jax.baselines.presets` gives per-task settings (one function per baseline).

The package imports none of its modules itself: a configuration (:mod:`~wr2l_jax.baselines.config`) loads without
the learners.
"""
