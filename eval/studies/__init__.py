"""Studies: one-off investigations behind figures in docs/, not part of the benchmark a user runs.

Each is a module run as ``python -m eval.studies.NAME`` (its docstring says what it measures and where its figures
are): :mod:`~eval.studies.creep` (contact creep and the contact-solver settings, docs/model.md),
:mod:`~eval.studies.fidelity` (the benchmark on several simulated robots side by side, docs/benchmark.md) and
:mod:`~eval.studies.headroom` (what hand-made changes of the PID's loops buy, docs/pid.md and docs/training.md).
They may import the product (``eval``'s other modules); the product imports none of them.
"""
