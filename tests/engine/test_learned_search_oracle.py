"""Search inside a learned model is as strong as known-rules search when the model is right.

Connect Four's rules written as a MuZero network (``connect4_rules_model``) are searched through
``networks.LearnedModel`` exactly as a trained net is (the root masked, every action inside the
tree, absorbing states after the end, rewards on edges, discount -1 across turns); known-rules
search gets the same priors and values. On solver-labelled positions the two choose the same
moves and make the same mistakes, so what a MuZero net loses against AlphaZero on them is the
model's, not the search's (docs/muzero.md#where-connect4s-end-game-goes-wrong)."""

import numpy as np
import pytest
import torch

import games
from engine import search_states
from selfplay.algorithms import muzero
from selfplay.commands.evaluate import benchmark_files, read_benchmark

from .connect4_rules_model import Connect4RulesModel, ZeroEvaluator, bottom_row

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def connect4():
    return games.make("connect4")


def _random_position(game, rng, plies):
    state = game.new_initial_state()
    for _ in range(plies):
        if state.is_terminal():
            break
        state.apply_action(int(rng.choice(np.flatnonzero(state.legal_actions_mask()))))
    return state


def test_the_rules_model_follows_the_real_game(connect4):
    """Its rewards and latent boards match the real game along random lines to the end."""
    model = Connect4RulesModel(bottom_row(connect4))
    rng = np.random.default_rng(1)
    moves = wins = 0
    for _ in range(60):
        state = _random_position(connect4, rng, int(rng.integers(0, 30)))
        if state.is_terminal():
            continue
        hidden = model.initial_inference(
            torch.as_tensor(state.observation(state.current_player())[None])).hidden
        while not state.is_terminal():
            action = int(rng.choice(np.flatnonzero(state.legal_actions_mask())))
            mover = state.current_player()
            out = model.recurrent_inference(hidden, torch.tensor([action]))
            state.apply_action(action)
            hidden = out.hidden
            real = state.returns()[mover] if state.is_terminal() else 0.0
            assert float(out.reward_scalar[0]) == real
            moves, wins = moves + 1, wins + (real == 1.0)
            if not state.is_terminal():
                np.testing.assert_array_equal(hidden[0, :2].numpy(),
                                              state.observation(state.current_player()))
        after = model.recurrent_inference(hidden, torch.tensor([0]))  # absorbing past the end
        assert float(after.reward_scalar[0]) == 0.0
        assert torch.equal(after.hidden, hidden)
    assert moves > 500 and wins > 30  # horizontal, vertical and diagonal wins among them


@pytest.mark.parametrize("benchmark", ["pons_L3_R1_end_easy", "pons_L2_R1_middle_easy"])
def test_a_perfect_learned_model_searches_as_the_known_rules_do(connect4, benchmark):
    positions = [p for f in benchmark_files([benchmark]) for p in read_benchmark(f.path, 100)]
    states = [games.play_actions(connect4, p.actions) for p in positions]
    model = Connect4RulesModel(bottom_row(connect4))
    learned = muzero.player(connect4, model, 50, name="rules model").choose(
        states, np.random.default_rng(0))
    known = search_states(connect4, states, ZeroEvaluator(connect4.num_actions),
                          num_simulations=50, rng=np.random.default_rng(0),
                          dirichlet_fraction=0.0, temperature=0.0).action
    # Ties between equal-valued moves may break differently; the choices are otherwise the same.
    assert np.mean(learned == known) >= 0.95
    mistakes = [sum(p.mistake(int(a)) for p, a in zip(positions, chosen))
                for chosen in (learned, known)]
    assert abs(mistakes[0] - mistakes[1]) <= 1
