"""`zeroplay play`: a game against the engine in the terminal."""

from __future__ import annotations

import sys

import numpy as np

from selfplay.arena.players import load_player

TOP_MOVES = 3


def read_move(state, ask) -> int | None:
    """Prompts until a legal action id arrives; None on end of input or 'quit'."""
    legal = state.legal_actions()
    while True:
        try:
            text = ask(f"your move {legal}: ").strip()
        except EOFError:
            return None
        if text in ("q", "quit", "exit"):
            return None
        try:
            action = int(text)
        except ValueError:
            print(f"expected an action id, one of {legal}; got {text!r}")
            continue
        if action not in legal:
            print(f"{action} is not legal here; legal actions are {legal}")
            continue
        return action


def describe_search(out, row: int = 0) -> str:
    """The engine's top moves with their visit shares, and its value."""
    visits = out.visit_counts[row]
    total = max(int(visits.sum()), 1)
    order = np.argsort(-visits, kind="stable")[:TOP_MOVES]
    moves = ", ".join(f"{int(a)} ({100 * visits[a] / total:.0f}%)" for a in order if visits[a] > 0)
    return f"engine: top moves {moves}; value {float(out.root_value[row]):+.2f} for the engine"


class Quit(Exception):
    """The person at the terminal ended the game (end of input, or 'quit')."""


class HumanPlayer:
    """The person at the terminal as an ``engine.Player``: asks for each position's move."""

    def __init__(self, ask=input, name: str = "you"):
        self.ask = ask
        self.name = name

    def choose(self, states, rng: np.random.Generator) -> np.ndarray:
        actions = []
        for state in states:
            action = read_move(state, self.ask)
            if action is None:
                raise Quit
            actions.append(action)
        return np.array(actions, np.int64)


def play_interactive(game, checkpoint: str, *, num_simulations: int, human_first: bool,
                     rng: np.random.Generator, ask=input, device: str = "cpu",
                     leaves_per_step: int = 1, search: str = "puct") -> int:
    engine = load_player(checkpoint, game, num_simulations, name="engine", device=device,
                         search=search, leaves_per_step=leaves_per_step)
    human = 0 if human_first else 1
    players = {human: HumanPlayer(ask), 1 - human: engine}
    state = game.new_initial_state()
    while not state.is_terminal():
        print(state)
        player = players[state.current_player()]
        if player is engine:
            out = engine.search([state], rng)  # the search behind choose, kept for its top moves
            action = int(out.action[0])
            print(describe_search(out))
            print(f"engine plays {action}")
        else:
            try:
                action = int(player.choose([state], rng)[0])
            except Quit:
                print("bye")
                return 0
        state.apply_action(action)
        sys.stdout.flush()
    print(state)
    outcome = state.returns()[human]
    print("you win" if outcome > 0 else "you lose" if outcome < 0 else "draw")
    return 0
