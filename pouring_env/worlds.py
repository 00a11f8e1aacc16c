"""Worlds: named physics variants of the pour, each a change a real robot meets.

A world is a set of ``SimConfig`` settings that differ from the shipped ones, each changing one
part of the physics (``mechanism``). Its configuration hashes differently
(``SimConfig.config_hash``), so its datasets, scenario banks and records never mix with the
shipped world's; datasets record the world's name in their manifest, and ``PouringSpill-v1``
takes ``world=`` and reports it in ``info["world"]``.

The magnitudes are fixed here before any adaptation run; which worlds shift the agent enough to
be kept is a study's question (the repository's world-shift benchmark). The worlds of
``HELD_OUT`` were fixed later, before any pour was simulated in them, to test adaptation on
shifts it was not designed on: no design choice may use them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Final, Literal

from pouring_env.paths import WORLD_SPLITS
from pouring_env.sim.config import SimConfig

Mechanism = Literal["none", "pose", "tilt speed", "material", "marble size", "restitution", "pose + material"]


@dataclass(frozen=True)
class World:
    """A named physics variant.

    Attributes:
        name: Its name (``WORLDS``' key).
        mechanism: The part of the physics it changes.
        description: What a real robot meets that this stands for.
        changes: ``SimConfig`` settings that differ from the shipped world.
    """

    name: str
    mechanism: Mechanism
    description: str
    changes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        fields = {f.name for f in dataclasses.fields(SimConfig)}
        unknown = set(self.changes) - fields
        if unknown:
            raise ValueError(f"world {self.name!r} changes unknown SimConfig settings {sorted(unknown)}")

    def config(self, base: SimConfig | None = None) -> SimConfig:
        """The simulator settings of this world (on ``base``, default the shipped settings)."""
        return dataclasses.replace(base or SimConfig(), **self.changes)


SHIPPED: Final = "shipped"

WORLDS: Final[dict[str, World]] = {
    w.name: w
    for w in (
        World(SHIPPED, "none", "the world the shipped data, model and agents come from"),
        World(
            "lip-back",
            "pose",
            "a calibration error of the pouring pose: the source's lip 1 cm further back from the "
            "target's near wall",
            {"lip_dx_m": -0.01},
        ),
        World(
            "fast-tilt",
            "tilt speed",
            "a hurried motion: the source tilts at 2 rad/s instead of 1",
            {"tilt_speed_rad_s": 2.0},
        ),
        World(
            "sticky",
            "material",
            "stickier marbles (rubber-coated or damp): sliding friction 0.8 instead of 0.4, rolling "
            "damping 2e-5 instead of 2e-6",
            {"friction": 0.8, "rolling_damping": 2e-5},
        ),
        World(
            "big-marbles",
            "marble size",
            "another batch of marbles: 1.8 cm instead of 1.5 cm across, counted by volume (90 fill "
            "the source instead of 155)",
            {"marble_radius_m": 0.009},
        ),
        # HELD_OUT: fixed before any pour in them (2026-12-22), used by no design choice
        World(
            "lip-back-2cm",
            "pose",
            "a larger calibration error of the pouring pose: the source's lip 2 cm further back "
            "(lip-back's mechanism at twice its magnitude)",
            {"lip_dx_m": -0.02},
        ),
        World(
            "sticky-lip-back",
            "pose + material",
            "two changes at once: lip-back's pose error and sticky's marbles",
            {"lip_dx_m": -0.01, "friction": 0.8, "rolling_damping": 2e-5},
        ),
        World(
            "lip-high",
            "pose",
            "the source held 3 cm higher above the target's rim (4.5 cm instead of 1.5): the marbles "
            "fall further and bounce out; the pour out of the source is unchanged, so only S's "
            "mechanism can move (RV is what leaves the source)",
            {"lip_dz_m": 0.045},
        ),
        World(
            "bouncy",
            "restitution",
            "harder contacts (glass on a ceramic cup): contact damping ratio 0.3 instead of 1, so "
            "marbles bounce",
            {"solref": (0.008, 0.3)},
        ),
    )
}
"""The worlds by name; ``shipped`` is the default everywhere."""

HELD_OUT: Final = ("lip-back-2cm", "sticky-lip-back", "lip-high", "bouncy")
"""Worlds fixed for the adaptation study's final only: another magnitude of a mechanism a design
world moved, a combination of two, one where only S's mechanism can move (by construction, to
test sparse against dense correction where they should differ), and a mechanism no design world
changed. Studies that choose or design leave them out (``DESIGN_WORLDS``)."""
DESIGN_WORLDS: Final = tuple(w for w in WORLDS if w not in HELD_OUT)
"""The worlds a design choice may look at."""


def get_world(name: str | World) -> World:
    """A world by name.

    Raises:
        ValueError: an unknown name (the message lists the worlds).
    """
    if isinstance(name, World):
        return name
    if name not in WORLDS:
        raise ValueError(f"world must be one of {sorted(WORLDS)}, got {name!r}")
    return WORLDS[name]


def world_dataset(world: str, split: str) -> str:
    """The name of a world's shipped dataset (``load_dataset``, ``scenarios=``, ``is_dataset``).

    The one mapping from a world to its folder: the shipped world's ``train`` and ``val`` are the
    package's own splits (``"train"``, ``"val"``); every other world's, and the shipped world's
    ``final`` pool, are ``worlds/<world>/<split>``. The name says nothing of whether it ships.

    Raises:
        ValueError: an unknown world, or a split outside ``WORLD_SPLITS``.
    """
    name = get_world(world).name
    if split not in WORLD_SPLITS:
        raise ValueError(f"split must be one of {list(WORLD_SPLITS)}, got {split!r}")
    if name == SHIPPED and split != "final":
        return split
    return f"worlds/{name}/{split}"


def world_of(config: SimConfig) -> str | None:
    """The name of the world whose settings ``config`` has (None for any other configuration)."""
    for world in WORLDS.values():
        if world.config() == config:
            return world.name
    return None
