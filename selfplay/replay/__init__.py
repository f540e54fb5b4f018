"""The replay buffer: games kept whole as segments, sampled as K-step windows."""
