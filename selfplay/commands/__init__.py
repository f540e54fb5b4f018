"""The user's commands: each verb's handler, and analyse, evaluate against a benchmark, play."""
