# td3_integral's env, wrappers and TD3 settings learned faster (docs/rl.md, "Learner throughput"):
# SBX's TD3 (JAX; pip install -e ".[fast-rl]") on 16 arms of the native vector env, 4 gradient
# steps per vector step (a replay ratio of 0.25 gradient steps per transition, td3_integral's is
# 1), a 3× replay buffer, 1 M agent steps. Saved as an SB3 TD3 policy (training.learners.exported).
# The `fast` recipe's learner on 16 envs at twice its replay ratio.
#   sma-gym train --recipe fast16 --seed 0
description: SBX TD3 (JAX) on 16 native envs, replay ratio 0.25, 1 M agent steps; td3_integral's env and wrappers
algo: sbx_td3
env: SMAArmEstimated-v0
eval_freq: 50000
hyperparams:
  n_timesteps: !!float 1e6
  n_envs: 16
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
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98
  train_freq: 1
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[64, 64])"
