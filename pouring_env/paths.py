"""Where the shipped data lives: inside the installed package (or an explicit setting), never
the current directory.

The datasets ship as package data (``pouring_env/data``): the splits ``train``, ``val`` and
``test``, and each world's pours under ``worlds/<world>/{train,val,final}``. A dataset is named
the same way everywhere (``load_dataset``, ``PouringSpill-v1``'s ``scenarios=``, the agents'
training data): ``"val"``, ``"worlds/lip-back/train"`` (``pouring_env.worlds.world_dataset`` makes
them); the older form with a ``data/`` prefix (``"data/val"``, which results files and model
metadata record) means the same. A name means the shipped dataset unless the cwd holds a dataset
at that path (``dataset_dir``); the suites, the envs' default banks, the named policies' training
pours and RL runs' banks always read the shipped one (``shipped_dir``), so that a name a record
holds means one dataset. Set ``POURING_SPILL_DATA`` to a folder of the same layout to use other
copies.

The published reference records of the benchmark suites ship inside the package too
(``pouring_env/reference``).
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath
from typing import Final, Literal

MANIFEST: Final = "manifest.json"
"""The file that makes a folder a dataset (``pouring_env.dataset``)."""
DATA_ENV: Final = "POURING_SPILL_DATA"
"""Environment variable naming the folder of the datasets (``train/``, ``val/``, ``test/``, ``worlds/``)."""
SPLITS: Final = ("train", "val", "test")
Split = Literal["train", "val", "test"]
WORLD_SPLITS: Final = ("train", "val", "final")
"""The datasets a world may ship (``worlds/<world>/<split>``; ``pouring_env.worlds.world_dataset``
names them): ``train`` (``PouringSpill-v2``'s reset bank, the agents' training pours), ``val`` (the
suites of ``evaluate --world``), ``final`` (the adaptation study's pool)."""

PACKAGE_DIR: Final = Path(__file__).resolve().parent
SHIPPED_DATA: Final = PACKAGE_DIR / "data"
REFERENCE_DIR: Final = PACKAGE_DIR / "reference"


def data_root() -> Path:
    """The folder of the shipped datasets: ``$POURING_SPILL_DATA``, else the package's own.

    Raises:
        FileNotFoundError: the setting names no directory.
    """
    setting = os.environ.get(DATA_ENV)
    if setting:
        root = Path(setting).expanduser()
        if not root.is_dir():
            raise FileNotFoundError(f"{DATA_ENV}={setting} is not a directory")
        return root
    return SHIPPED_DATA


def dataset_name(dataset: str | Path) -> str | None:
    """The shipped dataset a name means (``"val"``, ``"worlds/lip-back/train"``), with or without
    a ``data/`` prefix; None when it names none (a path of the user's own)."""
    parts = PurePosixPath(str(dataset).replace("\\", "/")).parts
    if parts[:1] == ("data",):
        parts = parts[1:]
    if len(parts) == 1 and parts[0] in SPLITS:
        return parts[0]
    if len(parts) == 3 and parts[0] == "worlds" and parts[2] in WORLD_SPLITS:
        return "/".join(parts)
    return None


def dataset_dir(dataset: str | Path) -> Path:
    """A dataset's directory: a path that holds a dataset (relative to the cwd), else a shipped
    dataset by name (``dataset_name``), resolved from the package wherever it is run from.

    A folder of the cwd that shares a shipped name but holds no dataset (a user's own ``train/``)
    does not hide the shipped one; one that holds a dataset is the user's, and wins. Where the
    shipped pours are meant whatever the cwd holds (a suite, the env's default bank), use
    ``shipped_dir``.
    """
    path = Path(dataset)
    name = dataset_name(dataset)
    if name is None or (path / MANIFEST).exists():
        return path  # a path of the user's own (the loader names a missing one in its error)
    return data_root() / name


def shipped_dir(dataset: str | Path) -> Path:
    """The shipped dataset a name means, from the package (or ``$POURING_SPILL_DATA``), never a
    folder of the cwd, even one holding a dataset of that name; any other path as it is."""
    name = dataset_name(dataset)
    return Path(dataset) if name is None else data_root() / name


def shipped_names() -> list[str]:
    """The names of the shipped datasets (``"train"``, ..., ``"worlds/<world>/<split>"``)."""
    root = data_root()
    names = [s for s in SPLITS if (root / s).is_dir()]
    names += sorted(
        f"worlds/{w.name}/{s.name}"
        for w in (root / "worlds").glob("*")
        for s in w.glob("*")
        if s.name in ("train", "val") and s.is_dir()
    )
    return names


def display_path(path: Path) -> str:
    """A shipped dataset's path as results files name it (``data/val``,
    ``data/worlds/lip-back/train``), anything else as given: the same from any directory."""
    resolved = Path(path).resolve()
    for root in {data_root().resolve(), SHIPPED_DATA}:
        try:
            return "data/" + resolved.relative_to(root).as_posix()
        except ValueError:
            continue
    return str(path)
