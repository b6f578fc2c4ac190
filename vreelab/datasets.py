"""Where the small real data sets that tests, notebooks and the demo use are found.

They ship in the repository's ``data/`` folder (each with its licence and
attribution); ``VREELAB_DATA`` points elsewhere if set.
"""

from __future__ import annotations

import os
from pathlib import Path


def data_path(*parts: str) -> Path:
    """Path of a shipped data set or file, e.g. ``data_path("calibration", "opencv-9x6-stereo")``.

    Raises
    ------
    ValueError
        When it does not exist, naming the folder searched.
    """
    root = Path(os.environ.get("VREELAB_DATA", Path(__file__).resolve().parent.parent / "data"))
    path = root.joinpath(*parts)
    if not path.exists():
        raise ValueError(f"{path}: data not found (set VREELAB_DATA to the folder holding it)")
    return path
