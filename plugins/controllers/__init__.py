"""The local controllers: the value function's own policy, and the relative-pose controller."""
