"""Players from names and checkpoints, arena matches between them, and Elo ratings."""
