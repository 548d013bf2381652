# ARS hyperparameters of spil's RL benchmark, rl-baselines3-zoo format.
# The same values serve every id and both modes (residual, scratch): only
# learning_starts (in steps: episodes x T), policy and HER follow from the id.
# Not tuned yet: rl-baselines3-zoo's pybullet values (spil.policy_search.sb3_algos.HYPERPARAMS).
# python -m rl_zoo3.train --algo ars --env <id> --gym-packages spil.envs
#     --conf-file <this file>
spil/KukaWritingVariedDense-v0:
  n_timesteps: 10000
  policy: 'LinearPolicy'
  normalize: 'dict(norm_obs=True, norm_reward=False)'
  n_envs: 1
  learning_rate: 0.02
  delta_std: 0.03
  n_delta: 32
  n_top: 4
  alive_bonus_offset: 0

spil/KukaWritingVariedSparse-v0:
  n_timesteps: 10000
  policy: 'LinearPolicy'
  normalize: 'dict(norm_obs=True, norm_reward=False)'
  n_envs: 1
  learning_rate: 0.02
  delta_std: 0.03
  n_delta: 32
  n_top: 4
  alive_bonus_offset: 0

spil/KukaPolishingVariedDense-v0:
  n_timesteps: 10000
  policy: 'LinearPolicy'
  normalize: 'dict(norm_obs=True, norm_reward=False)'
  n_envs: 1
  learning_rate: 0.02
  delta_std: 0.03
  n_delta: 32
  n_top: 4
  alive_bonus_offset: 0

spil/KukaPolishingVariedSparse-v0:
  n_timesteps: 10000
  policy: 'LinearPolicy'
  normalize: 'dict(norm_obs=True, norm_reward=False)'
  n_envs: 1
  learning_rate: 0.02
  delta_std: 0.03
  n_delta: 32
  n_top: 4
  alive_bonus_offset: 0
