"""Where a EuRoC (ASL) folder keeps its ground truth, and the origin imusim's export records.

Both directions use it: the EuRoC export writes the origin of its local frame R, and the
recorded-trajectory reader finds the ground truth in a folder and reads that origin back.  It
sits below both, so that the reader (a motion source) never imports the export.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["GROUND_TRUTH_PATHS", "ORIGIN_KEY", "find_ground_truth", "recorded_origin"]

#: Where the ground truth's data.csv is found in a folder given to the importer: the ASL layout
#: from its root, from mav0/, or the folder of the file itself.
GROUND_TRUTH_PATHS = (
    "mav0/state_groundtruth_estimate0/data.csv",
    "state_groundtruth_estimate0/data.csv",
    "data.csv",
)
#: The key of state_groundtruth_estimate0/sensor.yaml that records the geodetic origin of R.
ORIGIN_KEY = "imusim_origin"
_SENSOR_YAML_MAX_BYTES = 1 << 20


def find_ground_truth(path: Path) -> Path | None:
    """The ground truth data.csv of a EuRoC folder (None if it has none); a file as given."""
    path = Path(path)
    if not path.is_dir():
        return path
    return next((path / c for c in GROUND_TRUTH_PATHS if (path / c).is_file()), None)


def recorded_origin(data_csv: Path) -> dict | None:
    """The origin of R that imusim's export recorded beside ``data_csv`` (its sensor.yaml's
    :data:`ORIGIN_KEY`: a mapping of ``lat_deg``, ``lon_deg``, ``alt_m``); None when there is
    none (a EuRoC file from elsewhere, whose R has no geodetic anchor)."""
    import yaml

    from ...core.userfiles import UserFileError, read_bounded

    try:
        info = yaml.safe_load(
            read_bounded(Path(data_csv).parent / "sensor.yaml", _SENSOR_YAML_MAX_BYTES)
        )
        origin = info[ORIGIN_KEY]
    except (UserFileError, OSError, yaml.YAMLError, TypeError, KeyError, ValueError):
        return None
    return origin if isinstance(origin, dict) else None
