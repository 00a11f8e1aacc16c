"""``PouringSpill-v2``: ``PouringSpill-v1`` whose shifted worlds reset from their shipped banks."""

from __future__ import annotations

import warnings
from typing import Any

from pouring_env.dataset import is_complete_dataset
from pouring_env.envs.pouring_spill_v1 import PouringSpillV1Env
from pouring_env.paths import shipped_dir
from pouring_env.worlds import SHIPPED, get_world, world_dataset


def world_bank(world: str) -> str | None:
    """The shipped dataset whose spills a world's episodes start from (``worlds/<world>/train``;
    ``"train"`` for the shipped world), None when that world ships none, or only part of one (its
    generation still running: a bank is not drawn from before it is whole)."""
    name = world_dataset(world, "train")
    if get_world(world).name == SHIPPED:
        return name
    return name if is_complete_dataset(shipped_dir(name)) else None  # the folder v2 then loads


class PouringSpillV2Env(PouringSpillV1Env):
    """``PouringSpill-v1`` in which ``world=`` also picks the scenario bank: a shifted world's
    resets draw the spills of its shipped pours (``worlds/<world>/train``, recorded in that world)
    at no pour, as the shipped world's do, instead of simulating first pours.

    ## Arguments
    As ``PouringSpill-v1`` (keywords only). ``scenarios`` still overrides the bank; a world that
    ships no pours simulates its first pours, with a warning, as in v1.

    ## Version History
    - v2 (package 0.3.1): a shifted world resets from its shipped bank by default (a bank whose
      generation has not finished counts as none: a fix, no complete bank draws otherwise).
    - v1: a shifted world simulates its first pours unless ``scenarios`` is given.
    """

    def __init__(self, **kwargs: Any) -> None:
        world = kwargs.get("world", SHIPPED)
        if kwargs.get("scenarios") is None and not kwargs.get("simulated_resets"):
            bank = world_bank(world)
            kwargs["scenarios"] = None if bank is None else shipped_dir(bank)  # never a cwd folder
            if kwargs["scenarios"] is None and kwargs.get("simulated_resets") is None:
                # v1's warning would point the user to v2; say what v2 does instead
                warnings.warn(
                    f"PouringSpill-v2: world {world!r} ships no pours (or only part of its bank), so "
                    "its first pours are simulated until one spills (info['reset_pours'] counts them); "
                    "for free resets pass scenarios= a dataset recorded in that world "
                    "(pouring-spill generate --world)",
                    stacklevel=2,
                )
                kwargs["simulated_resets"] = True
        super().__init__(**kwargs)
