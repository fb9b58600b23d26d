from controllers.policy import PolicyController  # noqa: F401 - the RL-policy adapter (numpy only)
