# RecurrentPPO (sb3-contrib; RL Baselines3 Zoo calls it ppo_lstm) on the sma-gym envs: PPO's
# settings (ppo.yml) with an LSTM of 64 units in front of the actor and of the critic. Meant for
# the raw angle, `--env SMAArm-v0 --obs-wrapper angle`: the agent sees only the last measured angle,
# the voltage it applied and the reference, and must keep in its hidden state what an observer
# would estimate. The agent acts every 10 control periods (0.1 s) on actions rescaled to [-1, 1].
SMAArm-v0: &default
  n_envs: 8
  n_timesteps: !!float 3e5
  policy: 'MlpLstmPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_wrapper:
    - training.rl_wrappers.ActionRepeat:
        repeat: 10
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  n_steps: 256
  batch_size: 256
  gamma: 0.98
  gae_lambda: 0.95
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: lin_3e-4
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0, lstm_hidden_size=64)"

SMAArmEstimated-v0: *default
