"""Who says what a policy should command at each state, besides the recording (the
simulated person: :mod:`hgtool.sim.teacher`, :mod:`hgtool.sim.grasp_teacher`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from hgtool.learn.dataset import Trial
from hgtool.learn.evaluation import TrialError
from hgtool.learn.policy import Policy
from hgtool.rig import Rig


class Teacher(Protocol):
    """Who says what the policy should command at each state, besides the recording: the
    simulated person (``hgtool.sim.teacher.PersonTeacher``), asked again at every state."""

    def label_all(self, trials: Sequence[Trial]) -> list[Trial]:
        """The trials with each step's command replaced by the teacher's answer."""
        ...

    def nearby(self, trials: Sequence[Trial], copies: int, sigma_rad: float,
               rng: np.random.Generator) -> list[Trial]:
        """Copies of each of ``trials`` a little off its poses, labelled."""
        ...

    def views(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Object offsets, and whether the teacher would move at each (for the hold net)."""
        ...

    def closed_loop_errors(self, policy: Policy, trials: Sequence[Trial],
                           seed: int) -> list[TrialError]:
        """The paper's end error of ``trials`` with ``policy`` driving, closed loop."""
        ...

    def visited(self, policy: Policy, trials: Sequence[Trial], seed: int,
                part: tuple[int, int] = (0, 1)) -> list[Trial]:
        """The states ``policy`` goes to, driving the simulated rig from the starts of
        ``trials`` (``part`` (k, n): the k-th of n shares of them, a session of its own),
        labelled (a round of DAgger)."""
        ...


# the rig the recordings were made on, and their task → the teacher
TeacherFactory = Callable[[Rig, str], Teacher]
