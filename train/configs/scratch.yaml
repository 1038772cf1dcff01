# RL from scratch: PPO on ODD-v1's reward, no teacher, no clone (docs/training.md, "RL from scratch").
algo: ppo
seed: 1
total_timesteps: 12000000   # decisions: ~30 min on the 2 cores
torch_threads: 1
n_workers: 2
n_envs: 128
checkpoint_every: 2000000
keep_checkpoints: 3
eval_every: 1000000
eval_scenarios: [a_square, d_circle_y]
progress: true

normalize:
  reward: true
  clip_obs: 10.0

policy:
  hidden: [64, 64]
  activation: tanh

ppo:
  n_steps: 64
  batch_size: 4096
  n_epochs: 4
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  target_kl: 0.05
  vf_hidden: [128, 128]
  log_std_init: -1.5

imitation:
  enabled: false

env:
  action:
    base: ik
    ik_scale: [20.0, 0.3, 1.0, 0.3]
    ik_cubic: [60.0, 0.0, 0.0, 2.2]
    v_max: 3.0
    inputs: [v_cmd, x_int, yaw_int, d_err]
  decimation: 1
  max_episode_steps: 2000
  config: {}
  extra_reward: {lin_sq: 0.0, yaw_sq: 0.0, d_sq: 0.0, du_sq: 0.0}
  randomization:
    enabled: true
    widen: 1.0
    resample_steps: 8000
    motor_friction_scale: [0.7, 1.3]
    slide_friction_scale: [0.5, 1.5]
    action_latency_p: 0.5
    nominal_p: 0.1
  pushes:
    enabled: true
    rate: 0.5
    min_impulse: 6.0
    max_impulse: 22.0
    duration: 0.02
  curriculum:
    start: 0.2
    ramp: 0.3
