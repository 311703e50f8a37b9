"""Make docs/images/car.png, the README's picture of the quick start's dataset.

The dataset is the one ``imusim generate --profile car.yaml`` writes (seed 0), simulated in
memory here with the same numbers; :func:`imusim.analysis.trackplot.plot_track` draws it
(needs matplotlib: ``pip install 'imusim[plot]'``).

Run from the repository's root: ``python docs/examples/make_readme_figure.py``.
"""

from __future__ import annotations

from pathlib import Path

import imusim
from imusim.analysis.trackplot import plot_track

OUT = Path(__file__).resolve().parents[1] / "images" / "car.png"


def main() -> None:
    ds = imusim.simulate("car", seed=0)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    plot_track(ds, OUT, title="car.yaml: 17 min in Lisbon, automotive IMU, 5 Hz GNSS (seed 0)")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
