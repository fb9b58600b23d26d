# TD3 on the sma-gym envs, RL Baselines3 Zoo format. The agent acts every 10 control periods
# (0.1 s) on actions rescaled to [-1, 1]; observations are normalised (VecNormalize).
SMAArmEstimated-v0: &default
  n_timesteps: !!float 6e4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_wrapper:
    - training.rl_wrappers.ActionRepeat:
        repeat: 10
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  noise_type: 'normal'
  noise_std: 0.1
  learning_rate: !!float 1e-3
  buffer_size: 100000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: "dict(net_arch=[64, 64])"

SMAArm-v0: *default
