# Clone + RL, second version (docs/training.md, "Clone + RL, second version"): PPO on ODD-v1's reward from the
# e2e.yaml clone (init_from: train e2e.yaml with the same seed first), with an asymmetric critic (the plant's truth and
# the drawn robot), the built robot's imperfections in the randomisation (roller angles, wheel radii, slide friction
# and play), pushes U(2, 16) N s, a critic warm-up on the clone's rollouts, frozen normalisation, a small std, a
# learning rate decaying to 1/10, and a behaviour-cloning anchor to the clone that decays to a floor and stays: with
# the anchor gone, PPO bought fewer episode ends (slide end stops, falls) with a worse forward-speed tracking and a
# standing drift on every variant measured. ~15 min per seed on the 2 cores (after the clone's ~8-10).
algo: ppo
seed: 1
total_timesteps: 3000000   # decisions of the RL phase after imitation (the first critic_warmup of them: the critic only)
torch_threads: 1
n_workers: 2               # physics threads of the native vector env (all robots in one process)
n_envs: 128
checkpoint_every: 500000
keep_checkpoints: 12
eval_every: 250000
eval_scenarios: [a_square, d_circle_y]
progress: true
init_from: null           # the clone: --set init_from=runs/e2e_s1/bc/model.zip (python -m train --config
                           # train/configs/e2e.yaml --set seed=1 --out runs/e2e_s1 first)

normalize:
  reward: true
  clip_obs: 10.0

policy:
  hidden: [256, 256]
  activation: tanh

ppo:
  n_steps: 128
  batch_size: 4096
  n_epochs: 5
  learning_rate: 1.0e-4
  lr_final: 1.0e-5         # linear decay: the last iterate is the result, not a noisy point of a curve
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.1
  target_kl: 0.02
  vf_hidden: [256, 256]
  privileged_critic: true  # the critic sees the plant's truth and the drawn robot (train/asymmetric.py)
  log_std_init: -3.0       # the clone is precise: explore around it gently
  bc_coef: 20.0            # the anchor to the clone (train/guided_ppo.py) ...
  bc_decay_steps: 1500000  # ... falling over the first half of the RL phase ...
  bc_final: 10.0           # ... to a floor that stays (at 0, PPO drifted from the clone: docs/training.md)

imitation:                 # no imitation here: the clone is e2e.yaml's, as shipped (init_from below)
  enabled: false
  critic_warmup: 300000    # the critic learns the clone's returns first (actor and log std frozen)

env:
  action:
    base: ik               # the command's inverse kinematics + an integrated forward speed (policies/action_map.py)
    ik_scale: [20.0, 0.3, 1.0, 0.3]   # linear terms: m/s^2 of forward acceleration; m/s, rad/s, m/s of ydot, phidot,
    ik_cubic: [60.0, 0.0, 0.0, 2.2]   # ddot; cubic terms: 80 m/s^2 and 2.5 m/s at +-1, fine steps near 0
    v_max: 3.0             # m/s
    inputs: [v_cmd, x_int, yaw_int, d_err]
  decimation: 1
  max_episode_steps: 2000
  config: {}               # ODD-v1's task and reward as registered
  extra_reward:            # nothing on top of the env's reward but a smoothness regulariser of the network output
    lin_sq: 2.0            # - 2 |v_xy error|^2: the quadratic speed error, ranked as the benchmark's RMSE
    yaw_sq: 0.0
    d_sq: 0.0
    du_sq: 1.0
  randomization:
    enabled: true
    widen: 1.0
    extended: true         # + roller angles, wheel radii, slide friction, breakaway, asymmetry, play
    resample_steps: 8000
    motor_friction_scale: [0.7, 1.3]
    slide_friction_scale: [0.5, 1.5]
    action_latency_p: 0.5
    nominal_p: 0.1
  pushes:
    enabled: true
    rate: 0.3
    min_impulse: 2.0
    max_impulse: 16.0
    duration: 0.02
  curriculum:
    start: 1.0
    ramp: 0.0

final_eval:
  seeds: 2
  workers: 2
