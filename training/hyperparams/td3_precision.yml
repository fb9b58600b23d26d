# TD3 that pays for precision and trains on randomised plants, RL Baselines3 Zoo format
# (docs/rl.md, "Paying for the last degree"): td3.yml's entry plus
# - PrecisionReward (innermost, per control period): +0.5 inside ±0.5° and a log-shaped error
#   term (weight 0.5, e₀ = 0.5°, saturating at 10°) added to the env's own reward;
# - env_kwargs.randomize: every episode's plant drawn uniformly in ±20 % of nominal on the
#   non-temperature fields, the box of the benchmark's robustness study
#   (`training.robustness.plant_box()`; tests/test_rl_precision.py checks that they agree).
#   sma-gym train --algo td3 --hyperparams-file training/hyperparams/td3_precision.yml
SMAArmEstimated-v0: &default
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs:
    randomize:
      h0: [16.0, 24.0]
      r_e: [3.44, 5.16]
      c_p: [669.92, 1004.88]
      J: [0.00042, 0.00063]
      b: [0.024, 0.036]
      m_load: [0.024, 0.036]
      k_s: [0.08, 0.12]
  env_wrapper:
    - training.rl_wrappers.PrecisionReward:
        bonus: 0.5
        tolerance_deg: 0.5
        log_weight: 0.5
        log_scale_deg: 0.5
        log_cap_deg: 10.0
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
