"""The training spine: the loop, its actors and learner, and the records they pass."""
