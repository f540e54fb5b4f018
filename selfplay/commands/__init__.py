"""The user's commands that are not training: analyse, evaluate against a benchmark, play."""
