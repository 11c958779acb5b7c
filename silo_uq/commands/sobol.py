"""``silo-uq sobol``: Sobol indices of the QoIs and of M(t), Q(t), and the sensitivity report."""
from __future__ import annotations

from silo_uq import model

from ..common import add_study_arguments, load_study, opened_executor, power_of_two
from ..files import Staging

QOI_DEFAULT = ",".join(model.QOI_NAMES)


def add(sub):
    """Register the command."""
    p = sub.add_parser("sobol", help="Sobol sensitivity of the QoIs and of M(t), Q(t)",
                       description="Sobol indices (SALib) of each QoI on each scene, sampling only the parameters "
                                   "that reach it; writes OUT/sobol.csv and a sensitivity report. Scenes: --scenes, "
                                   "else those of --data, else the paper's grid.")
    add_study_arguments(p)
    p.add_argument("--qoi", default=QOI_DEFAULT,
                   help="comma-separated QoIs (default: t_surge and flow_ratio on mixture scenes, t_empty and "
                        "q_initial on dry and water scenes; with --qoi or --scenes, every QoI named on every scene)")
    p.add_argument("--n", type=power_of_two, default=1024, help="starting base sample N (default 1024)")
    p.add_argument("--n-max", type=power_of_two, default=2**16, help="cap on N (default 65536)")
    p.add_argument("--tol", type=float, default=0.02,
                   help="target widest 95%% half-width of any total index (default 0.02)")
    p.add_argument("--second-order", action="store_true", help="also second-order indices (OUT/sobol_s2.csv)")
    p.add_argument("--time-n", type=power_of_two, default=256,
                   help="base sample N of the time-resolved indices of M(t), Q(t) (default 256)")
    p.add_argument("--times", type=int, default=20, help="times per curve for the time-resolved indices (default 20)")
    p.add_argument("--no-time-resolved", action="store_true", help="skip the time-resolved indices")
    p.set_defaults(run=_run)


def options_from(args):
    """The :class:`~silo_uq.workflow.SobolOptions` of the arguments."""
    from ..workflow import SobolOptions

    return SobolOptions(qois=tuple(q.strip() for q in args.qoi.split(",") if q.strip()), n=args.n, n_max=args.n_max,
                        tol=args.tol, second_order=args.second_order, time_n=args.time_n, times=args.times,
                        time_resolved=not args.no_time_resolved,
                        every_qoi=bool(args.scenes) or args.qoi != QOI_DEFAULT)


def _run(args) -> None:
    from ..workflow import run_sobol
    from ..workflow.sensitivity import sobol_tasks

    options = options_from(args)
    study = load_study(args, need_data=False)
    sobol_tasks(study, options)
    staging = Staging(args.out, "sobol")
    with opened_executor(args) as executor:
        result = run_sobol(study, options, executor=executor)
        result.write(staging.dir, executor)
    staging.publish()
    print(result.summary(args.out))
