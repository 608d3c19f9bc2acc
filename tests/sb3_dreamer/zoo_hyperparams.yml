# A tiny DreamerV3 for tests/test_zoo.py: a few dozen updates on Pendulum-v1, no learning.
Pendulum-v1:
  n_timesteps: 300
  policy: MlpPolicy
  size: debug
  batch_size: 4
  batch_length: 16
  train_ratio: 32
  learning_rate: 0.001
  learning_starts: 64
  buffer_size: 2000
  config:
    imag_last: 4
    warmup: 10
