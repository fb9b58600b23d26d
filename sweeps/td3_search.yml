# An Optuna search of TD3's learning rate, batch size and discount on the EKF-UI estimate: 20
# trials of 2 seeds at 40 k agent steps, each trial's value its mean held-out staircase RMSE.
# The study is the SQLite file <out>/search/optuna.db; on several machines, give a database URL
# (storage: postgresql://user@host/db) and start a driver on each.
#   sma-gym sweep sweeps/td3_search.yml [--address HEAD:6379] [--resume]
name: td3-search
train:
  algos: [td3]
  variants:
    ekf_ui: {env: SMAArmEstimated-v0}
  seeds: [0, 1]
  n_timesteps: 40000
  eval_freq: 10000
  checkpoint_freq: 10000
  evaluation: {task: steps, seeds: [100, 101, 102, 103, 104]}
search:
  n_trials: 20
  trials_at_once: 2
  metric: rmse_deg
  direction: minimize
  sampler: tpe
  seed: 0
  space:
    learning_rate: {low: 1.0e-4, high: 3.0e-3, log: true}
    batch_size: {choices: [64, 128, 256]}
    gamma: {choices: [0.95, 0.98, 0.99]}
