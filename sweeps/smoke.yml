# A sweep small enough for CI (under a minute on 2 cores): four evaluation cells (two classic
# controllers on the nominal and a heavier plant, 0.3 of the step-up scenario) and one tiny TD3
# training cell. sma-gym sweep sweeps/smoke.yml [--address HOST:PORT] [--serial]
name: smoke
evaluate:
  controllers: [lqr, pid]
  plants:
    nominal: {}
    heavy: {m_load: 0.06}
  scenarios: [step-up]
  seeds: [0]
  scale: 0.3
  group_by: [controller, plant]
  metrics: [rmse_deg, energy_J, peak_T_C]
train:
  algos: [td3]
  variants:
    ekf_ui: {env: SMAArmEstimated-v0}
  seeds: [0]
  # one checkpoint, at the end: a worker that dies mid-cell starts it afresh, so the result is
  # the serial run's; sweeps/observability.yml checkpoints every 20 k steps
  n_timesteps: 300
  eval_freq: 300
  checkpoint_freq: 300
  eval_episodes: 1
  hyperparams:
    tiny: {learning_starts: 100, buffer_size: 1000, batch_size: 32, train_freq: 4, gradient_steps: 1}
  evaluation: {task: steps, seeds: [100], env_kwargs: {episode_seconds: 10}}
  group_by: [algo, variant]
  metrics: [rmse_deg, peak_T_C, mean_return]
