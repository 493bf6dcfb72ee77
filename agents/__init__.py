"""The corridor dilemma and the agents that play it."""
