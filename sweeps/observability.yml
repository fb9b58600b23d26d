# What the observer buys an RL agent, as a sweep: 4 observations × 3 algorithms × 5 seeds = 60
# training runs, and 5 of RecurrentPPO on the raw angle (its memory in place of an observer),
# each evaluated on five held-out staircase episodes (docs/rl.md, "What the observer buys an RL
# agent"). About 15 minutes per run on one core: 15 hours on 2 cores, or
# an hour on a 30-CPU cluster:
#   sma-gym sweep sweeps/observability.yml --address HEAD:6379 --out /shared/sweeps/observability
name: observability
train:
  algos: [ppo, sac, td3]
  variants:
    raw: {env: SMAArm-v0, obs_wrapper: history}         # measured angle + voltage history
    ekf_ui: {env: SMAArmEstimated-v0}                   # the EKF-UI estimate
    ekf: {env: SMAArmEstimated-v0, env_kwargs: {observer: ekf}}   # the EKF without unknown input
    oracle: {env: SMAArm-v0, obs_wrapper: oracle}       # the true state
    lstm: {env: SMAArm-v0, obs_wrapper: angle, algos: [ppo_lstm]}   # last angle + voltage, an LSTM policy
  seeds: [0, 1, 2, 3, 4]
  # the YAML's budgets (training/hyperparams/<algo>.yml); evaluations and checkpoints every 20 k
  eval_freq: 20000
  checkpoint_freq: 20000
  evaluation: {task: steps, seeds: [100, 101, 102, 103, 104]}
  group_by: [variant, algo]
  metrics: [rmse_deg, peak_T_C, episodes_over_T_max, mean_return]
