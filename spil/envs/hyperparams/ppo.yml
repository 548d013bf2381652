# PPO hyperparameters of spil's RL benchmark, rl-baselines3-zoo format.
# The same values serve every id and both modes (residual, scratch): only
# learning_starts (in steps: episodes x T), policy and HER follow from the id.
# Not tuned yet: rl-baselines3-zoo's pybullet values (spil.policy_search.sb3_algos.HYPERPARAMS).
# python -m rl_zoo3.train --algo ppo --env <id> --gym-packages spil.envs
#     --conf-file <this file>
spil/KukaWritingVariedDense-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'

spil/KukaWritingVariedSparse-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'

spil/KukaWritingVariedGoalSparse-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'

spil/KukaWritingVariedGoalDense-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'

spil/KukaPolishingVariedDense-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'

spil/KukaPolishingVariedSparse-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'

spil/KukaPolishingVariedGoalSparse-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'

spil/KukaPolishingVariedGoalDense-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 128
  gamma: 0.99
  gae_lambda: 0.9
  n_epochs: 20
  ent_coef: 0.0
  sde_sample_freq: 4
  max_grad_norm: 0.5
  vf_coef: 0.5
  learning_rate: !!float 3e-05
  use_sde: true
  clip_range: 0.4
  policy_kwargs: 'dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))'
