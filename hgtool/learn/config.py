"""What training is asked to do (``hgtool train``'s options) and how it reports progress."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

Arch = Literal["hierarchical", "flat"]
CENTER_MAX_SAMPLES = 16_384


@dataclass(frozen=True)
class TrainConfig:
    arch: Arch = "hierarchical"
    history: int = 3
    hidden: int = 32
    epochs: int = 300
    rollout_epochs: int = 150
    val_fraction: float = 0.2
    seed: int = 0
    teacher_forcing: bool = True  # level n learns from the recorded lower angles
    include_failed: bool = False
    settle_steps: int = 0  # steps of holding still appended to centred trials (learning only)
    cut_idle: bool = True  # learn from the first movement on (see dataset.without_idle_start)
    # what the nets learn at each state: the simulated person's answer (learn.teacher), or
    # the recorded command (the paper's way); auto: the person where the rig was simulated
    teacher: Literal["auto", "person", "commands"] = "auto"
    hold: bool = True  # also learn when the person lets go of the stick (policy.Hold)
    hold_views: int = 2000  # with the person as teacher: views all over the image they judge
    nearby: int = 4  # with the person as teacher: copies of each trial a little off its poses
    nearby_deg: float = 3.0  # how far off (std of the base yaw, and as much of the reach)
    # with the person as teacher: rounds of DAgger (the policy drives at the training
    # places, the person labels where it went, the nets learn again); None: the task's
    # default (GRASP_DAGGER_ROUNDS for a pick; none for centring, where they did not help)
    dagger_rounds: int | None = None
    # the most samples one net is fitted on (a seeded random choice of them beyond that):
    # what keeps training time flat in the number of trials (model.sampled); None: all;
    # auto: CENTER_MAX_SAMPLES for centring, all for a pick (see samples)
    max_samples: int | Literal["auto"] | None = "auto"
    # processes beside this one for the fits that do not wait for one another and the
    # held-out trials' dry runs (learn.workers); auto: for large recordings, on 2+ cores
    workers: int | Literal["auto"] = 0

    def samples(self, task: str) -> int | None:
        """The most samples one net of ``task`` is fitted on (None: all). Auto samples a
        centring net's and not a pick's: sampled, a pick's nets lifted at 17 of 20 new
        places where all their samples gave 19 (seed 6's recording, places of seed 9)."""
        if self.max_samples == "auto":
            return CENTER_MAX_SAMPLES if task == "center" else None
        return self.max_samples


@dataclass(frozen=True)
class Progress:
    """Callbacks for a progress display: a level starts (level, epochs), an epoch ends."""

    level_start: Callable[[str, int], None] = lambda name, epochs: None
    epoch: Callable[[int], None] = lambda epoch: None
    level_end: Callable[[int, int], None] = lambda epochs_run, best: None
