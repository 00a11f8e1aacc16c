"""Where the shipped data lives: resolved from the installed package (or an explicit setting),
never from the current directory.

The datasets (``data/train``, ``data/val``, ``data/test``) sit beside the packages in the source
tree, so an editable install (``pip install -e <clone>``) finds them wherever it is run from. Set
``POURING_SPILL_DATA`` to a folder holding ``train/``, ``val/`` and ``test/`` to use other
copies (e.g. with a wheel install, which carries the code but not the datasets).

The published reference records of the benchmark suites ship inside the package
(``pouring_env/reference``) and need no setting.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Final, Literal

DATA_ENV: Final = "POURING_SPILL_DATA"
"""Environment variable naming the folder of the datasets (``train/``, ``val/``, ``test/``)."""
SPLITS: Final = ("train", "val", "test")
Split = Literal["train", "val", "test"]

PACKAGE_DIR: Final = Path(__file__).resolve().parent
SOURCE_ROOT: Final = PACKAGE_DIR.parent
"""The folder holding the packages: the clone's root for an editable install."""
REFERENCE_DIR: Final = PACKAGE_DIR / "reference"


def data_root() -> Path:
    """The folder of the shipped datasets: ``$POURING_SPILL_DATA``, else ``data/`` of the source
    tree the package was installed from.

    Raises:
        FileNotFoundError: neither exists (a wheel install without the setting).
    """
    setting = os.environ.get(DATA_ENV)
    if setting:
        root = Path(setting).expanduser()
        if not root.is_dir():
            raise FileNotFoundError(f"{DATA_ENV}={setting} is not a directory")
        return root
    root = SOURCE_ROOT / "data"
    if not root.is_dir():
        raise FileNotFoundError(
            f"the datasets are not beside the installed package ({root}); install from a clone "
            f"(pip install -e <clone>) or set {DATA_ENV} to a folder holding {', '.join(SPLITS)}"
        )
    return root


def dataset_dir(dataset: str | Path) -> Path:
    """A dataset's directory: a shipped split by name (``"val"``), a path that exists, or a
    shipped split named by its path in the source tree (``"data/val"``, the form the model files'
    metadata and older results use), resolved from the package when it is not under the cwd."""
    path = Path(dataset)
    if str(dataset) in SPLITS:
        return data_root() / str(dataset)
    if path.exists():
        return path
    if not path.is_absolute() and len(path.parts) == 2 and path.parts[0] == "data" and path.name in SPLITS:
        return data_root() / path.name
    return path  # the loader names it in its error


def display_path(path: Path) -> str:
    """A shipped dataset's path as the source tree names it (``data/val``), anything else as given:
    what results files record, so they read the same from any directory."""
    try:
        return Path(path).resolve().relative_to(SOURCE_ROOT).as_posix()
    except ValueError:
        return str(path)
