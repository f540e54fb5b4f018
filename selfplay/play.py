"""`zeroplay play`: a game against the engine in the terminal."""

from __future__ import annotations

import sys

import numpy as np

from selfplay.agents import load_player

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


def play_interactive(game, checkpoint: str, *, num_simulations: int, human_first: bool,
                     rng: np.random.Generator, ask=input) -> int:
    player = load_player(checkpoint, game, num_simulations, name="engine")
    state = game.new_initial_state()
    human = 0 if human_first else 1
    while not state.is_terminal():
        print(state)
        if state.current_player() == human:
            action = read_move(state, ask)
            if action is None:
                print("bye")
                return 0
        else:
            out = player.search([state], rng)  # the search behind choose, kept for its top moves
            action = int(out.action[0])
            print(describe_search(out))
            print(f"engine plays {action}")
        state.apply_action(action)
        sys.stdout.flush()
    print(state)
    outcome = state.returns()[human]
    print("you win" if outcome > 0 else "you lose" if outcome < 0 else "draw")
    return 0
