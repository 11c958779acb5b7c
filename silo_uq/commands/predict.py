"""``silo-uq predict``: the QoIs at scenes nobody measured, from a comparison of variants."""
from __future__ import annotations

from pathlib import Path

from ..common import SCENES_HELP
from ..files import Staging


def add(sub):
    """Register the command."""
    from ..workflow.prediction import DEFAULT_METHOD
    from silo_uq.uq.prediction import METHODS

    p = sub.add_parser("predict", help="the QoIs at scenes nobody measured, from a comparison of variants",
                       description="Predict t_surge, both flow ratios, t_empty and q_initial at the scenes of "
                                   "--scenes from the folder of `silo-uq compare` (or `study --variants`): "
                                   "OUT/prediction.csv and OUT/prediction.html (docs/guide/predict.md).")
    p.add_argument("--from", dest="source", required=True, type=Path,
                   help="the folder of `silo-uq compare` or `silo-uq study --variants`")
    p.add_argument("--scenes", required=True, help=SCENES_HELP)
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help=f"model: the preferred variant; stacked: the variants by their LOO stacking weights; "
                        f"discrepancy: the preferred variant corrected by what it misses at the measured scenes "
                        f"(default {DEFAULT_METHOD}, the one the validation supports)")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(run=_run)


def _run(args) -> None:
    from silo_uq.uq.study import parse_scenes

    from ..workflow.prediction import read_comparison, run_prediction

    comparison = read_comparison(args.source)
    scenes = parse_scenes(args.scenes, comparison.study)
    staging = Staging(args.out, "predict")
    result = run_prediction(comparison.study, comparison, scenes, args.method)
    result.write(staging.dir)
    staging.publish()
    print(f"predict: {len(scenes)} scenes by the {args.method} method in {result.seconds:.1f} s; wrote "
          f"{args.out / 'prediction.csv'}; open {args.out / 'prediction.html'}")
