# The shipped policy (policies/shipped/learned.*): end to end, the network outputs the wheel commands itself (no PID in
# the loop; the ik action map integrates its forward acceleration and adds the command's inverse kinematics).
# train/ppo.py: DAgger on the native vector env from a teacher whose labels follow the applied actions (the PID's law
# on the student's own states, plus reflexes against pushes: train/teacher.py), into an SB3 PPO actor; no RL phase
# after it (total_timesteps 0: PPO from the clone made it worse, docs/training.md). ~10 min on the 2 cores.
algo: ppo
seed: 1
total_timesteps: 0         # decisions of the RL phase after imitation: none (PPO from the clone made it worse)
torch_threads: 1
n_workers: 2               # physics threads of the native vector env (all robots in one process)
n_envs: 64
checkpoint_every: 250000
keep_checkpoints: 12
eval_every: 250000
eval_scenarios: [a_square, d_circle_y]
progress: true

normalize:
  reward: true
  clip_obs: 10.0

policy:
  hidden: [256, 256]
  activation: tanh

ppo:
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  learning_rate: 1.0e-4
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.1
  target_kl: 0.02
  log_std_init: -3.0       # the clone is precise: explore around it gently

imitation:
  enabled: true
  teacher: pid
  iterations: 8
  steps: 1000
  beta_decay: 0.5
  noise: 0.05
  gradient_steps: 1500
  batch_size: 4096
  learning_rate: 1.0e-3
  critic_warmup: 200000
  loss_weights: [4.0, 1.0, 1.0, 2.0]  # the forward acceleration first: its errors are integrated into the speed
  far_weight: 0.2          # samples pitched beyond 0.15 rad (pushed, falling) count less: precision where it drives
  loop_integrators: false  # the teacher's steering/distance speed integrators off: labels a function of the input
  speed_gain_scale: 1.1    # the teacher's balance-loop speed gain x 1.1: xdot 2.6 % closer than the PID's
  steering_gain_scale: 1.5 # its steering speed gain x 1.5: phidot 4.6 % closer (ydot 1 % further)
  reflex:                  # what the teacher adds to the PID's law against pushes (train/teacher.py:Reflex)
    v_max: 3.0             # m/s: the forward-speed limit (the PID's 2.0 turns x pushes above ~16.75 N s into falls)
    rate_gain: 20.0        # squeeze reflex: spacing rate against the draw-wire rate beyond 0.15 m/s ...
    rate_deadzone: 0.15
    accel_gain: 0.05       # ... and against the lateral accelerometer beyond 8 m/s^2 (sees the push at once)
    accel_deadzone: 8.0
    limit: 2.0             # m/s

env:
  action:
    base: ik               # the command's inverse kinematics + an integrated forward speed (policies/action_map.py)
    ik_scale: [20.0, 0.3, 1.0, 0.3]   # linear terms: m/s^2 of forward acceleration; m/s, rad/s, m/s of ydot, phidot,
    ik_cubic: [60.0, 0.0, 0.0, 2.2]   # ddot; cubic terms: 80 m/s^2 and 2.5 m/s at +-1, fine steps near 0
    v_max: 3.0             # m/s
    inputs: [v_cmd, x_int, yaw_int, d_err]
  decimation: 1
  max_episode_steps: 2000
  config: {}               # ODD-v1's task (DAgger reads no reward; until 2026-12-21 this set ODD-v0's kernel weights)
  extra_reward:
    lin_sq: 2.0
    yaw_sq: 0.1
    d_sq: 0.0
    du_sq: 1.0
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
    start: 1.0
    ramp: 0.0

final_eval:
  seeds: 2
  workers: 2
