"""Make docs/figures/: run the study on the bundled SYNTHETIC data and keep
the figures the documentation shows (a few minutes on 2 cores)::

    python docs/make_figures.py
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

#: The study's figures the documentation shows.
FIGURES = ("qoi_grid_t_surge.png", "qoi_grid_flow_ratio.png", "sobol_heatmap_mixture_t_surge.png",
           "calibration_fit_mixture.png", "calibration_corner.png", "bands_flow_at_level_mixture.png",
           "bands_flow_rate_mixture.png")


def main() -> None:
    import silo_uq as su

    target = Path(__file__).resolve().parent / "figures"
    target.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        su.study(workers=2).write(folder)
        for name in FIGURES:
            shutil.copyfile(Path(folder) / name, target / name)
            print(target / name)


if __name__ == "__main__":
    main()
