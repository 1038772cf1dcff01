"""The task layer: what a run of the robot is measured on and with, shared by eval, training and the robot runtime's
tools. :mod:`~odd_gym.tasks.scenarios` (the paper's experiments and more, as command schedules),
:mod:`~odd_gym.tasks.metrics` (tracking, path, energy, success from a run's log) and
:mod:`~odd_gym.tasks.episode` (a policy object through a scenario on an env). The randomisation ranges are
:mod:`odd_gym.randomization`. Nothing here imports policies, training, eval or the runtime.
"""
