# PPO on ODD-v0 (train/ppo.py). The keys and their defaults are train/config.py's typed sections (an unknown key
# is refused); docs/training.md explains the choices. Overrides on the command line: --set key.sub=value.
algo: ppo
seed: 1
total_timesteps: 3000000    # decisions (SB3 timesteps) = env steps / decimation
torch_threads: 1           # see docs/training.md: the envs and the network share the 2 cores
n_workers: 2               # physics threads of the training env (all robots in one process)
n_envs: 64
checkpoint_every: 250000   # decisions; a kill loses at most this many
keep_checkpoints: 3
eval_every: 250000         # decisions between points of the training curve (curve.csv)
eval_scenarios: [a_square, d_circle_y]
progress: true

normalize:
  reward: true             # VecNormalize return scaling; its statistics are saved with every checkpoint
  clip_obs: 10.0

policy:                    # the actor (what the export writes into the ONNX graph); SAC's critics use the same
  hidden: [128, 128]
  activation: tanh

ppo:                       # stable_baselines3.PPO (train/config.py:PpoSettings)
  n_steps: 128             # x 64 envs = 8192 decisions per update
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.995             # per decision (5 ms): a 1 s horizon (0.98 with decimation 4)
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03
  vf_hidden: [128, 128]    # the critic
  log_std_init: -1.5       # std 0.22 of the [-1, 1] outputs: exploration noise the PD loops ride out

env:
  action:                  # network output -> wheel command (policies/action_map.py), exported with the policy
    base: pid              # the network corrects the tuned cascade PID (policies/action_map.py); null: pure network
    correction: loops      # three outputs added inside the PID: pitch reference, ydot_B, ddot (policies/pid.py);
                           # forward: one common-mode wheel-speed correction; full: one per wheel (docs/training.md)
    loop_scale: [0.0, 0.0, 1.0]  # rad, m/s, m/s: what an output of +-1 adds (loops). The shipped run uses the
                                 # spacing-rate channel only: the pitch and ydot channels cost tracking (see docs)
    washout_s: 1.5         # s: the loops correction is high-passed, so it shapes transients but holds no
                           # steady offset (without it PPO learned a constant lean that made the robot drift)
    residual_scale: 0.2    # forward/full: correction range, normalised wheel speed (x 50 rad/s); without a base
                           # and > 0 the network commands a *change* of the wheel-speed target instead
  decimation: 1            # k: the network decides every k env steps and its output is held (the PID runs at
                           # 200 Hz); 4 and 2 were tried for the three-channel correction (docs/training.md), but a
                           # squeeze of the slides after a lateral push lasts ~40 ms: the reaction needs 200 Hz
  max_episode_steps: 2000  # env steps: 10 s
  config:                  # odd_gym.config.EnvConfig overrides
    reward_kind: kernels   # the residual policy was trained on ODD-v0's exp-kernel reward
    reward: {track_lin: 1.5, effort: 0.3}   # effort 0.05 -> 0.3: current at the limit must cost
  extra_reward:            # quadratic tracking penalties on top of the env's reward (train/randomization.py)
    lin_sq: 2.0            # the speed transients after a command step: 99 % of the PID's error (eval.limits)
    yaw_sq: 0.1
    d_sq: 0.0
    du_sq: 1.0             # the network output's step-to-step change (against a 100 Hz limit cycle)
  randomization:
    enabled: true
    widen: 1.0             # the benchmark's ranges (odd_gym/randomization.py), plus the extras below
    resample_steps: 8000    # steps on one randomised robot before the next is drawn (rebuild ~25 ms)
    motor_friction_scale: [0.7, 1.3]
    slide_friction_scale: [0.5, 1.5]
    action_latency_p: 0.5
    nominal_p: 0.1
  pushes:
    enabled: true
    rate: 0.5              # per second (one push per ~2 s)
    min_impulse: 8.0       # N s, uniform in [min, max] x curriculum: most pushes near the PID's limits (11 N s
    max_impulse: 16.0      # along y, 16.75 along x), where there is something to learn
    duration: 0.02
  curriculum:
    start: 0.3             # command ranges and push impulses start at 0.3 x ...
    ramp: 0.5              # ... and reach 1 x at half of the training

final_eval:
  seeds: 2
  workers: 2
