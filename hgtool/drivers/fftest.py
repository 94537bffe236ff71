"""Which way does the stick push? ``hgtool fftest`` finds the rig file's ``force_signs``.

Whether the kernel's direction means the way the stick is pushed or pulled differs between
sticks: play a force meant to push right, then forward, ask which way the stick moved, and
turn the answers into per-axis signs.
"""

from __future__ import annotations

from collections.abc import Callable

MOVES = {"r": (1, 0), "l": (-1, 0), "f": (0, 1), "b": (0, -1), "n": (0, 0)}
TRIALS = (("right", 1.0, 0.0), ("forward", 0.0, 1.0))


def signs_from_answers(right: str, forward: str) -> tuple[float, float]:
    """Signs that make a force meant for +x / +y move the stick right / forward."""
    rx, ry = MOVES[right]
    fx, fy = MOVES[forward]
    if ry or fx:
        raise ValueError("the stick moved across the axis: the axes may be swapped")
    if rx == 0 or fy == 0:
        raise ValueError("the stick must move along the axis the force was played on; check "
                         "that a hand is on the grip (its sensor cuts the motors otherwise)")
    return (float(rx), float(fy))


def run_fftest(play: Callable[[float, float, float], None],
               ask: Callable[[str], str], level: float, seconds: float) -> tuple[float, float]:
    """``play(fx, fy, seconds)`` renders a force; ``ask(prompt)`` returns r/l/f/b/n."""
    answers = []
    for name, fx, fy in TRIALS:
        play(fx * level, fy * level, seconds)
        answers.append(ask(f"A force meant to push the stick {name} was played. Which way did "
                           "it move? [r]ight, [l]eft, [f]orward, [b]ack, [n]ot at all"))
    return signs_from_answers(*answers)
