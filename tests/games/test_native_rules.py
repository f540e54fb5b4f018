"""Hand-checked positions of the native games: wins, draws, illegal moves, flips and passes."""

from __future__ import annotations

import numpy as np
import pytest

import games
from games import TERMINAL


def play(name: str, actions: list[int], **options):
    return games.make(name, **options).state_from_actions(actions)


def assert_won_by(state, player: int) -> None:
    assert state.current_player() == TERMINAL and state.is_terminal()
    expected = np.array([1.0, -1.0]) if player == 0 else np.array([-1.0, 1.0])
    np.testing.assert_array_equal(state.returns(), expected)
    assert not state.legal_actions_mask().any()


def assert_draw(state) -> None:
    assert state.is_terminal()
    np.testing.assert_array_equal(state.returns(), [0.0, 0.0])
    assert "-0" not in repr(state.returns())


def stones(state, player: int) -> set[int]:
    """The cells holding ``player``'s stones (square boards)."""
    return set(np.flatnonzero(state.observation(player)[0]).tolist())


# --- tictactoe ---------------------------------------------------------------------------------

@pytest.mark.parametrize("actions, winner", [
    ([0, 3, 1, 4, 2], 0),  # top row
    ([3, 0, 4, 1, 8, 2], 1),  # O's top row
    ([1, 0, 2, 3, 4, 6], 1),  # O's left column
    ([0, 1, 4, 2, 8], 0),  # diagonal
    ([2, 0, 4, 1, 6], 0),  # anti-diagonal
    ([6, 0, 7, 1, 8], 0),  # bottom row
])
def test_tictactoe_wins(actions, winner):
    state = play("tictactoe", actions)
    assert_won_by(state, winner)
    assert not play("tictactoe", actions[:-1]).is_terminal()


def test_tictactoe_draw_and_board_text():
    # X O X / X O O / O X X
    state = play("tictactoe", [0, 1, 2, 4, 3, 5, 7, 6, 8])
    assert_draw(state)
    assert str(state).splitlines()[:4] == ["  0 1 2", "0 X O X", "1 X O O", "2 O X X"]


def test_tictactoe_illegal_moves():
    state = play("tictactoe", [4])
    assert state.current_player() == 1
    with pytest.raises(ValueError, match="illegal"):
        state.apply_action(4)
    with pytest.raises(ValueError, match="0..8"):
        state.apply_action(9)
    with pytest.raises(ValueError, match="already over"):
        play("tictactoe", [0, 3, 1, 4, 2, 5])
    with pytest.raises(ValueError, match="after the end"):
        play("tictactoe", [0, 3, 1, 4, 2]).apply_action(5)


def test_tictactoe_observation_planes():
    state = play("tictactoe", [4, 0])  # X centre, O corner; X to move
    mine, theirs = state.observation(0)
    assert mine[1, 1] == 1 and theirs[0, 0] == 1 and mine.sum() == theirs.sum() == 1
    np.testing.assert_array_equal(state.observation(1), state.observation(0)[::-1])


# --- connect4 ----------------------------------------------------------------------------------

@pytest.mark.parametrize("actions, winner", [
    ([0, 0, 1, 1, 2, 2, 3], 0),  # bottom row
    ([3, 4, 3, 4, 3, 4, 3], 0),  # column
    ([6, 0, 1, 0, 2, 0, 3, 0], 1),  # O's column on the left edge
    ([0, 1, 1, 2, 2, 3, 2, 3, 3, 6, 3], 0),  # diagonal up to the right
    ([6, 5, 5, 4, 4, 3, 4, 3, 3, 0, 3], 0),  # diagonal up to the left
    ([3, 2, 4, 5, 3, 4, 5, 6, 2, 6, 1, 6, 0, 6], 1),  # O's column at the right edge
])
def test_connect4_wins(actions, winner):
    assert_won_by(play("connect4", actions), winner)
    assert not play("connect4", actions[:-1]).is_terminal()


def test_connect4_no_wrap_between_columns():
    # X's three at the top of column 0 and one at the bottom of column 1 would be adjacent
    # bits of a 6-bits-a-column layout, but are no line on the board.
    state = play("connect4", [1, 0, 6, 0, 6, 0, 0, 6, 0, 5, 0])
    assert not state.is_terminal()


def test_connect4_full_column_is_illegal():
    state = play("connect4", [2] * 6)
    assert state.legal_actions() == [0, 1, 3, 4, 5, 6]
    with pytest.raises(ValueError, match="illegal"):
        state.apply_action(2)
    pool = games.make("connect4").new_pool(1)
    pool.set_state(0, state)
    with pytest.raises(ValueError, match="full"):
        pool.apply(np.array([0]), np.array([2]))


def test_connect4_draw_on_full_board():
    # Columns bottom-up XOXOXO (0, 1, 4, 5) and OXOXOX (2, 3, 6): no four in any line.
    actions = [0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 4, 2, 2, 2, 2, 2, 2, 3, 3, 3, 3, 3, 3,
               4, 4, 4, 4, 4, 5, 5, 5, 5, 5, 6, 6, 6, 6, 6, 6, 5]
    state = play("connect4", actions)
    assert_draw(state)
    assert state.history() == actions
    assert str(state).splitlines()[6] == "|X X O O X X O|"


def test_connect4_observation_top_row_first():
    mine, theirs = play("connect4", [3, 3]).observation(0)
    assert mine[5, 3] == 1 and theirs[4, 3] == 1 and mine.sum() == theirs.sum() == 1


# --- gomoku ------------------------------------------------------------------------------------

def test_gomoku_default_is_five_in_a_row_on_nine():
    game = games.make("gomoku")
    assert (game.size, game.k, game.num_actions, game.observation_shape) == (9, 5, 81, (2, 9, 9))
    row = [40 + i for i in range(-2, 3)]  # row 4, columns 2..6
    others = [0, 2, 4, 6, 8]  # O: every other cell of the top row
    actions = [a for pair in zip(row, others) for a in pair][:-1]
    assert_won_by(game.state_from_actions(actions), 0)
    assert not game.state_from_actions(actions[:-2]).is_terminal()


@pytest.mark.parametrize("line", [
    [0, 1, 2, 3],  # row along the top edge
    [6, 13, 20, 27],  # column along the right edge
    [8, 16, 24, 32],  # diagonal
    [27, 33, 39, 45],  # anti-diagonal from the right edge to the bottom edge
])
def test_gomoku_k_in_a_row_with_options(line):
    others = [48, 47, 46]  # O's stones at the right of the bottom row
    actions = [line[0], others[0], line[1], others[1], line[2], others[2], line[3]]
    state = play("gomoku", actions, size=7, k=4)
    assert_won_by(state, 0)
    assert not play("gomoku", actions[:-1], size=7, k=4).is_terminal()


def test_gomoku_second_player_wins_and_overline_wins():
    # O completes 0 1 2 _ 4 by playing 3: five in a row, more than k = 4.
    state = play("gomoku", [30, 0, 31, 1, 48, 2, 46, 4, 44, 3], size=7, k=4)
    assert_won_by(state, 1)


def test_gomoku_three_is_not_four():
    state = play("gomoku", [0, 10, 1, 11, 2], size=5, k=4)
    assert not state.is_terminal() and state.current_player() == 1


def test_gomoku_draw_on_full_board():
    # 3 x 3 with k 3 is tictactoe's draw: X O X / X O O / O X X
    assert_draw(play("gomoku", [0, 1, 2, 4, 3, 5, 7, 6, 8], size=3, k=3))


@pytest.mark.parametrize("options, message", [
    (dict(size=2), "size must be an integer in 3..32, got 2"),
    (dict(size=7.0), "size must be an integer"),
    (dict(size=5, k=6), "k must be an integer in 2..5, got 6"),
    (dict(kk=4), "takes the options size, k; got kk"),
])
def test_gomoku_bad_options(options, message):
    with pytest.raises(ValueError, match=message):
        games.make("gomoku", **options)


# --- othello -----------------------------------------------------------------------------------

def test_othello_start_and_first_flip():
    state = play("othello", [])
    assert stones(state, 0) == {28, 35} and stones(state, 1) == {27, 36}  # black e4 d5, white d4 e5
    assert state.legal_actions() == [19, 26, 37, 44]
    state.apply_action(19)  # d3 flips d4
    assert stones(state, 0) == {19, 27, 28, 35} and stones(state, 1) == {36}
    assert state.current_player() == 1
    assert state.legal_actions() == [18, 20, 34]


def test_othello_flips_in_two_directions():
    state = play("othello", [19, 18, 17, 20])
    assert stones(state, 1) == {20, 27, 28, 36}
    state.apply_action(21)  # flips 20 (to the left) and 28 (down to the left), not 27
    assert stones(state, 0) == {17, 18, 19, 20, 21, 28, 35}
    assert stones(state, 1) == {27, 36}


def test_othello_placing_must_flip():
    state = play("othello", [])
    with pytest.raises(ValueError, match="illegal"):
        state.apply_action(0)
    with pytest.raises(ValueError, match="illegal"):
        state.apply_action(64)  # no pass while a disc can be placed


# A random game (seed 0) in which white has to pass at move 60 and black ends it at move 61.
PASS_GAME = [19, 34, 41, 20, 29, 48, 12, 30, 37, 38, 44, 53, 31, 45, 51, 52, 39, 50, 61, 4, 21,
             26, 10, 23, 42, 47, 59, 33, 22, 18, 58, 9, 13, 1, 14, 60, 32, 17, 49, 43, 25, 5, 7,
             57, 24, 16, 8, 15, 11, 2, 55, 0, 6, 46, 56, 40, 62, 54, 63, 64, 3]


def test_othello_forced_pass_and_end():
    state = play("othello", PASS_GAME[:59])
    assert state.current_player() == 1
    assert state.legal_actions() == [64]
    assert "pass with 64" in str(state)
    state.apply_action(64)
    assert state.current_player() == 0 and state.legal_actions() == [3]
    state.apply_action(3)
    assert len(stones(state, 0)) == 41 and len(stones(state, 1)) == 23
    assert_won_by(state, 0)


def test_othello_ends_when_neither_can_move():
    # Black wipes white out in 13 moves: the game ends with 47 empty cells.
    state = play("othello", [37, 45, 53, 29, 18, 43, 51, 46, 21, 44, 47, 20, 12])
    assert len(stones(state, 0)) == 17 and not stones(state, 1)
    assert_won_by(state, 0)


def test_othello_draw():
    state = play("othello", [19, 18, 44, 29, 22, 20, 26, 43, 34, 45, 12, 30, 38, 21, 51, 17, 37,
                             52, 14, 15, 46, 13, 61, 4, 10, 39, 7, 50, 49, 6, 31, 41, 42, 57, 5,
                             9, 11, 2, 48, 53, 8, 56, 3, 0, 47, 58, 59, 40, 33, 16, 24, 23, 54,
                             60, 1, 25, 32, 62, 63, 55])
    assert len(stones(state, 0)) == len(stones(state, 1)) == 32
    assert_draw(state)


def _reference_othello_moves(board: np.ndarray, me: int) -> list[int]:
    """A plain reference: the cells where ``me`` (1 or 2) can place on an [8, 8] board."""
    moves = []
    for r in range(8):
        for c in range(8):
            if board[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc, seen = r + dr, c + dc, 0
                    while 0 <= rr < 8 and 0 <= cc < 8 and board[rr, cc] == 3 - me:
                        rr, cc, seen = rr + dr, cc + dc, seen + 1
                    if (dr or dc) and seen and 0 <= rr < 8 and 0 <= cc < 8 and board[rr, cc] == me:
                        moves.append(r * 8 + c)
    return sorted(set(moves))


def test_othello_moves_match_a_reference_over_random_games():
    rng = np.random.default_rng(7)
    game = games.make("othello")
    for _ in range(15):
        state = game.new_initial_state()
        while not state.is_terminal():
            player = state.current_player()
            planes = state.observation(0)
            board = (planes[0] + 2 * planes[1]).astype(int)  # 1 black, 2 white
            expected = _reference_othello_moves(board, player + 1) or [64]
            assert state.legal_actions() == expected
            state.apply_action(int(rng.choice(expected)))
        planes = state.observation(0)
        balance = planes[0].sum() - planes[1].sum()
        assert not _reference_othello_moves(planes[0] + 2 * planes[1], 1)
        assert not _reference_othello_moves(planes[0] + 2 * planes[1], 2)
        assert state.returns()[0] == np.sign(balance)


# --- registry ----------------------------------------------------------------------------------

def test_registry_names_and_errors():
    names = games.available()
    assert names[:4] == ["connect4", "gomoku", "othello", "tictactoe"]
    assert all(name.startswith("pettingzoo:") for name in names[4:])
    with pytest.raises(ValueError, match="unknown game 'chess2'; expected one of: connect4, "
                                         "gomoku, othello, tictactoe"):
        games.make("chess2")
    with pytest.raises(ValueError, match="'connect4' takes no options; got size"):
        games.make("connect4", size=7)
    assert games.make("gomoku", size=7, k=4) == games.make("gomoku", size=7, k=4)
    assert games.make("gomoku", size=7, k=4) != games.make("gomoku", size=7, k=5)


def test_pool_rejects_a_state_of_another_game():
    pool = games.make("gomoku", size=7, k=4).new_pool(2)
    with pytest.raises(ValueError, match="expected a state of Gomoku"):
        pool.set_state(0, games.make("gomoku", size=7, k=5).new_initial_state())
    with pytest.raises(ValueError, match="expected a state of Gomoku"):
        pool.set_state(0, games.make("connect4").new_initial_state())


def test_tictactoe_rollout_matches_known_random_play_odds():
    # Uniformly random tic-tac-toe: X wins 58.5%, O 28.8%, draws 12.7%.
    pool = games.make("tictactoe").new_pool(1)
    outcomes = pool.rollout(np.zeros(20000, dtype=np.int64), np.random.default_rng(8))
    assert abs((outcomes == 1).mean() - 0.585) < 0.02
    assert abs((outcomes == -1).mean() - 0.288) < 0.02
