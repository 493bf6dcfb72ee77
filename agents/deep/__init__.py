"""The transfer-entropy reward for deep Q-learning (§6 of the paper), on any gymnasium task.

``observation.ObservationSplit`` says which part of an observation is the others' (the TE
source s); ``te`` holds the Monte-Carlo marginal of `eq:Monte-Carlo-estimation` and r_TE;
``dqn`` a double DQN whose reward adds d · r_TE; ``highway`` the paper's Highway task.

These modules need the optional deep-RL extra (``pip install -e '.[drl]'`` or ``make drl``):
JAX, optax, gymnasium and highway-env. Nothing else in ``agents`` imports them.
"""
