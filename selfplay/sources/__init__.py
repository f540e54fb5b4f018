"""Self-play sources: where the actors run (local, process, ray) and how games and weights travel."""
