"""The stages of a study, one function each, shared by the command line and
the Python API (docs/extending.rst).

Each ``run_*`` takes a :class:`~silo_uq.uq.study.Study` (and the result it
builds on) and returns a frozen result object that carries what was
computed and has ``write(out)``, which writes exactly the files of the
matching command into the folder ``out``.  A command is: arguments →
``Study`` → ``run_*`` → ``write(staging)`` → publish; ``silo_uq.calibrate``
and the other API functions return the same objects.

==================  ======================  ==============================
function            result                  command
==================  ======================  ==============================
``run_sobol``       :class:`Sensitivity`    ``silo-uq sobol``
``run_calibration`` :class:`Calibration`    ``silo-uq calibrate``
``run_propagation`` :class:`Propagation`    ``silo-uq propagate``
``run_surge``       :class:`SurgeMeasurement` ``silo-uq surge``
``run_comparison``  :class:`Comparison`     ``silo-uq compare``
``run_prediction``  :class:`Prediction`     ``silo-uq predict``
``run_study``       :class:`StudyResult`    ``silo-uq study``
==================  ======================  ==============================
"""
from .calibration import Calibration, SamplerOptions, prepare_posterior, run_calibration
from .comparison import Comparison, check_variants, read_surge, run_comparison
from .crossval import FOLDS, CrossValidation, run_cross_validation
from .notes import Note
from .prediction import ComparisonFiles, Prediction, read_comparison, run_prediction
from .propagation import Propagation, PropagationOptions, run_propagation
from .sensitivity import Sensitivity, SobolOptions, run_sobol
from .study import StudyOptions, StudyResult, run_study
from .surge import SurgeMeasurement, run_surge

__all__ = ["FOLDS", "Calibration", "Comparison", "ComparisonFiles", "CrossValidation", "Note", "Prediction", "Propagation", "PropagationOptions",
           "SamplerOptions", "Sensitivity", "SobolOptions", "StudyOptions", "StudyResult", "SurgeMeasurement",
           "check_variants", "prepare_posterior", "read_comparison", "read_surge", "run_calibration", "run_comparison",
           "run_cross_validation", "run_prediction", "run_propagation", "run_sobol", "run_study", "run_surge"]
