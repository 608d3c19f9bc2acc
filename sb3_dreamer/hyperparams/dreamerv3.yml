# DreamerV3 hyper-parameters for RL Baselines3 Zoo (python -m sb3_dreamer.zoo train --algo dreamerv3 ...).
# Any key is a DreamerV3 constructor argument (size, train_ratio, batch_size, batch_length,
# buffer_size, learning_starts, config, compile, ...) or a Zoo key (n_timesteps, n_envs, policy,
# env_kwargs, normalize, ...). The learning rate must be a number: the recipe has its own warm-up.

# presets.CPU at train ratio 128, as measured in docs/recipe.md: mean return about -220
# after 15 K steps (7.4 K updates; 6-7 min on a CPU with compiled loops, 25-29 min eager).
Pendulum-v1: &cpu_gym
  n_timesteps: 15000
  policy: MlpPolicy
  size: debug
  batch_size: 8
  batch_length: 32
  train_ratio: 128
  learning_rate: 0.001
  buffer_size: 30000
  config:
    imag_last: 8
    warmup: 100

# The same settings: mean return 500 +- 0 after 15 K steps.
CartPole-v1:
  <<: *cpu_gym

# The three Newton tasks: the model of the cpu protocol (experiments/protocol.py): size1m widths,
# batch 8 x 32 imagining from the last 8 states, 32 worlds at ratio 16, learning rate 3e-4,
# actor_max_std 0.4, compiled loops. Through the Zoo each world is its own one-world env in a
# DummyVecEnv; examples/pretrain.py --preset cpu steps all 32 in one NewtonVecEnv instead.
# OrbitalNavigation-v0 with these settings reached progress 0.78 after 250 K steps
# (examples/checkpoints/README.md); the other two have no measured run yet.
newton_tasks/OrbitalNavigation-v0: &cpu_newton
  n_timesteps: 1000000
  n_envs: 32
  policy: MultiInputPolicy
  size: size1m
  batch_size: 8
  batch_length: 32
  train_ratio: 16
  learning_rate: 0.0003
  buffer_size: 1000000
  compile: true
  config:
    imag_last: 8
    actor_max_std: 0.4

newton_tasks/PlanetaryTraversal-v0:
  <<: *cpu_newton

newton_tasks/Screwdriving-v0:
  <<: *cpu_newton
