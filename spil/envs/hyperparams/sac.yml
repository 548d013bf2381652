# SAC hyperparameters of spil's RL benchmark, rl-baselines3-zoo format.
# The same values serve every id and both modes (residual, scratch): only
# learning_starts (in steps: episodes x T), policy and HER follow from the id.
# Not tuned yet: rl-baselines3-zoo's pybullet values (spil.policy_search.sb3_algos.HYPERPARAMS).
# python -m rl_zoo3.train --algo sac --env <id> --gym-packages spil.envs
#     --conf-file <this file>
spil/KukaWritingVariedDense-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  n_envs: 1
  learning_starts: 1000
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'

spil/KukaWritingVariedSparse-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  n_envs: 1
  learning_starts: 1000
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'

spil/KukaWritingVariedGoalSparse-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  n_envs: 1
  learning_starts: 1000
  replay_buffer_class: 'HerReplayBuffer'
  replay_buffer_kwargs: 'dict(n_sampled_goal=4, goal_selection_strategy=''future'')'
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'

spil/KukaWritingVariedGoalDense-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  n_envs: 1
  learning_starts: 1000
  replay_buffer_class: 'HerReplayBuffer'
  replay_buffer_kwargs: 'dict(n_sampled_goal=4, goal_selection_strategy=''future'')'
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'

spil/KukaPolishingVariedDense-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  n_envs: 1
  learning_starts: 1200
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'

spil/KukaPolishingVariedSparse-v0:
  n_timesteps: 10000
  policy: 'MlpPolicy'
  n_envs: 1
  learning_starts: 1200
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'

spil/KukaPolishingVariedGoalSparse-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  n_envs: 1
  learning_starts: 1200
  replay_buffer_class: 'HerReplayBuffer'
  replay_buffer_kwargs: 'dict(n_sampled_goal=4, goal_selection_strategy=''future'')'
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'

spil/KukaPolishingVariedGoalDense-v0:
  n_timesteps: 10000
  policy: 'MultiInputPolicy'
  n_envs: 1
  learning_starts: 1200
  replay_buffer_class: 'HerReplayBuffer'
  replay_buffer_kwargs: 'dict(n_sampled_goal=4, goal_selection_strategy=''future'')'
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  use_sde: true
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: 'dict(log_std_init=-3.0, net_arch=[400, 300])'
