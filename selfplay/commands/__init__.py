"""The user's commands that are not training: analyse positions, evaluate against a benchmark, play."""
