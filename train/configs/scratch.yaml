# RL from scratch: PPO on ODD-v1's reward (odd_gym.config.MeasuredReward), no teacher, no clone, no extra reward
# terms (docs/training.md, "RL from scratch"). Every key is a train/config.py field; --set key.sub=value overrides.
algo: ppo
seed: 1
total_timesteps: 8000000   # decisions (5 ms each): ~17-20 min on the 2 cores
torch_threads: 1
n_workers: 2               # MuJoCo batch threads of the training env
n_envs: 128                # robots in one process on the batched plant
checkpoint_every: 1000000
keep_checkpoints: 10
eval_every: 500000         # decisions between training-curve points (a_square, d_circle_y, nominal robot)
eval_scenarios: [a_square, d_circle_y]
progress: true

normalize:
  reward: true
  clip_obs: 10.0

policy:
  hidden: [64, 64]         # the actor, exported; small: the map below does the kinematics
  activation: tanh

ppo:
  n_steps: 64              # x 128 robots = 8192 decisions per update
  batch_size: 4096
  n_epochs: 4
  learning_rate: 3.0e-4
  gamma: 0.995             # per decision: a 1 s horizon (a speed change is a lean, then the speed: ~0.5-1 s)
  gae_lambda: 0.95
  clip_range: 0.2
  target_kl: 0.02
  vf_hidden: [128, 128]
  log_std_init: [-2.0, -3.5, -3.5, -2.0]  # per output: forward acceleration std 0.14 (2.7 m/s^2 of noise), the ydot
                           # and phidot corrections 0.03 (9 mm/s, 30 mrad/s: the PID's errors are 15, 25), ddot 0.14
                           # (the slide-spreading reflex that survives a sideways push is found through it)
  privileged_critic: true  # the critic sees the plant's truth and the drawn robot (train/asymmetric.py)

imitation:
  enabled: false

env:
  action:                  # the e2e policy's map (policies/action_map.py): a structure, not a teacher
    base: ik               # forward acceleration integrated into the commanded speed + the command's inverse
    ik_scale: [20.0, 0.3, 1.0, 0.3]   # kinematics with corrections of ydot, phidot, ddot
    ik_cubic: [60.0, 0.0, 0.0, 2.2]
    v_max: 3.0
    inputs: [v_cmd, x_int, yaw_int, d_err]
  decimation: 1
  max_episode_steps: 2000
  config: {}               # ODD-v1's task and reward as gym.make gives them
  extra_reward:            # training-only terms: - 2 |v_xy error|^2 (m/s)^2 beside ODD-v1's Huber terms, which
    lin_sq: 2.0            # are linear beyond 0.75 m/s of xdot error (a 2nd scratch run drifted at 1 m/s standing),
    pos_sq: 5.0            # and - 5 x_int^2 (m): the forward position drift, which a speed term prices at the
                           # drift speed's square (standing drift 56-127 mm/s without it, 6-30 with it)
  randomization:
    enabled: true
    widen: 1.0
    resample_steps: 8000
    motor_friction_scale: [0.7, 1.3]
    slide_friction_scale: [0.5, 1.5]
    action_latency_p: 0.5
    nominal_p: 0.1
  pushes:                  # around the PID's limits (11 N s sideways, 16.75 forward): survivable ones dominate.
    enabled: true          # U(6, 22) N s at 0.5/s (the e2e DAgger's) drove a first scratch run to a fast drift
    rate: 0.3              # and 1000-step episodes after 5 M decisions (docs/training.md)
    min_impulse: 2.0
    max_impulse: 12.0
    duration: 0.02
  curriculum:              # commands and pushes from 0.2 x to 1 x over the first 30 % of the run
    start: 0.2
    ramp: 0.3
