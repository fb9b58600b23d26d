# The recipe of the shipped policy training/policies/td3_integral_ekfui (docs/rl.md, "Integral
# action through the observation"): training/hyperparams/td3_integral.yml's entry, SB3 TD3 on one
# env, 150 k agent steps (about 8 min on 2 cores). sma-gym train --recipe td3_integral --seed 4
description: SB3 TD3 on one env with the error integral, PrecisionReward and the ±20 % plant box (the shipped td3_integral_ekfui)
algo: td3
env: SMAArmEstimated-v0
eval_freq: 10000
hyperparams:
  n_timesteps: !!float 1.5e5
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
