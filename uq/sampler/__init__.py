"""The MCMC sampler of a calibration, in parts that compose (as emcee's own):

- :mod:`~uq.sampler.density`: the log-posterior in unconstrained coordinates (:class:`Posterior`);
- :mod:`~uq.sampler.moves`: the project's emcee moves (Gibbs sweeps, independence proposals, drags);
- :mod:`~uq.sampler.schedule`: the default move schedule (:func:`default_moves`) and its description;
- :mod:`~uq.sampler.run`: the loop (:func:`calibrate`) and its result;
- :mod:`~uq.sampler.laplace`: the MAP start and its Gaussian approximation;
- :mod:`~uq.sampler.convergence`: burn-in, thinning, R-hat and ESS;
- :mod:`~uq.sampler.chainstore`: the resumable HDF5 chain.

A new proposal is an emcee ``Move`` handed to :func:`calibrate` as
``moves=[(move, weight), ...]``; the schedule is part of the chain's
fingerprint, so a stored chain is never resumed under another kernel.
"""
from .density import Posterior, split_curves
from .run import CalibrationResult, Check, calibrate, fingerprint, initial_walkers
from .schedule import DEFAULT_WEIGHTS, default_moves, describe_moves

__all__ = ["CalibrationResult", "Check", "DEFAULT_WEIGHTS", "Posterior", "calibrate", "default_moves",
           "describe_moves", "fingerprint", "initial_walkers", "split_curves"]
