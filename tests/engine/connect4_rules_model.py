"""Connect Four's real rules written as a MuZero network: h, g and f with the ``MuZeroNet``
interface that ``networks.LearnedModel`` searches, and no learning in them.

The latent state is the observation (the mover's stones, the opponent's) plus a plane that is 1
once the game is over. g drops the mover's stone in the column, gives reward 1 when it makes
four in a row, and hands the board to the other player; a finished game stays as it is (MuZero's
absorbing states, reward 0), and a full column ends it with reward -1 (the tree below the root
has no legal mask; the prior keeps search off such moves). f gives the legal columns equal
priors and every position the value 0, the same as :class:`ZeroEvaluator` gives known-rules
search, so the two searches can be compared move for move.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

ROWS, COLUMNS = 6, 7
FULL_COLUMN_LOGIT = -20.0


def _four_in_a_row(stones: torch.Tensor) -> torch.Tensor:
    """stones [B, 1, ROWS, COLUMNS] (0/1) -> [B] bool: four in a row on any line."""
    diagonals = torch.zeros(2, 1, 4, 4, dtype=stones.dtype)
    for i in range(4):
        diagonals[0, 0, i, i] = diagonals[1, 0, i, 3 - i] = 1
    lines = (F.conv2d(stones, diagonals), F.conv2d(stones, torch.ones(1, 1, 1, 4)),
             F.conv2d(stones, torch.ones(1, 1, 4, 1)))
    return torch.stack([(line >= 4).flatten(1).any(1) for line in lines]).any(0)


class Connect4RulesModel(nn.Module):
    """A perfect learned model of connect4 (see the module docstring). ``bottom_row``: the row
    index of the board's bottom row in the game's observation."""

    def __init__(self, bottom_row: int):
        super().__init__()
        self.unused = nn.Parameter(torch.zeros(1))  # LearnedModel reads the device from one
        self.num_actions = COLUMNS
        self.observation_shape = (2, ROWS, COLUMNS)
        self.hidden_shape = (3, ROWS, COLUMNS)
        self.bottom_row = bottom_row
        self.top_row = ROWS - 1 - bottom_row

    def _prediction(self, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        full = (hidden[:, 0, self.top_row] + hidden[:, 1, self.top_row]) > 0
        over = hidden[:, 2, 0, 0] > 0
        logits = torch.where(full & ~over[:, None], FULL_COLUMN_LOGIT, 0.0)
        return logits, torch.zeros(len(hidden))

    def initial_inference(self, obs: torch.Tensor) -> SimpleNamespace:
        hidden = torch.cat([obs, torch.zeros(len(obs), 1, ROWS, COLUMNS)], 1)
        logits, value = self._prediction(hidden)
        return SimpleNamespace(hidden=hidden, policy_logits=logits, value_scalar=value)

    def recurrent_inference(self, hidden: torch.Tensor, actions: torch.Tensor) -> SimpleNamespace:
        board = hidden.clone()
        rows = torch.arange(len(board))
        over = board[:, 2, 0, 0] > 0
        heights = ((board[:, 0] + board[:, 1]) > 0)[rows, :, actions].sum(1)
        full = heights >= ROWS
        live = torch.nonzero(~over & ~full).flatten()
        row = self.bottom_row - heights if self.bottom_row else heights
        board[live, 0, row[live], actions[live]] = 1.0
        won = _four_in_a_row(board[:, :1]) & ~over & ~full
        filled = ((board[:, 0] + board[:, 1]) > 0).flatten(1).all(1)
        ended = (over | won | filled | full).float()[:, None, None].expand(-1, ROWS, COLUMNS)
        following = torch.stack([board[:, 1], board[:, 0], ended], 1)
        following[over] = hidden[over]
        reward = torch.where(full & ~over, -1.0, won.float())
        logits, value = self._prediction(following)
        return SimpleNamespace(hidden=following, reward_scalar=reward, policy_logits=logits,
                               value_scalar=value)


class ZeroEvaluator:
    """Known-rules leaf evaluation with the rules model's f: equal priors, value 0."""

    def __init__(self, num_actions: int):
        self.num_actions = num_actions

    def evaluate(self, pool, slots, rng):
        return np.zeros((len(slots), self.num_actions), np.float32), np.zeros(len(slots))


def bottom_row(game) -> int:
    """Where connect4's observation puts the bottom row: the first stone's row."""
    state = game.new_initial_state()
    state.apply_action(0)
    return int(np.argwhere(state.observation(state.current_player())[1] > 0)[0][0])
