# td3_integral.yml with a ±30 % randomize box instead of ±20 %, so that the ±20 % box of the
# robustness Monte Carlo lies inside the training plants (docs/rl.md, "Integral action through
# the observation").
#   sma-gym train --algo td3 --hyperparams-file training/hyperparams/td3_integral_box30.yml
SMAArmEstimated-v0: &default
  n_timesteps: !!float 1.5e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs:
    randomize:
      h0: [14, 26]
      r_e: [3.01, 5.59]
      c_p: [586.18, 1088.62]
      J: [0.0003675, 0.0006825]
      b: [0.021, 0.039]
      m_load: [0.021, 0.039]
      k_s: [0.07, 0.13]
  env_wrapper:
    - training.rl_wrappers.PrecisionReward:
        bonus: 0.5
        tolerance_deg: 0.5
        log_weight: 0.5
        log_scale_deg: 0.5
        log_cap_deg: 10.0
    - training.rl_wrappers.ActionRepeat:
        repeat: 10
    - training.rl_wrappers.ErrorIntegral:
        limit_rad_s: 0.05
        error_clip_rad: 0.0175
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
