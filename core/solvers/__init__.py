"""Eigensolvers under :class:`eigengrad.SpectralBasis`, one module per step, imported one way
(factorization <- lanczos <- direct <- multilevel <- dispatch; choice and subspace beside):

- :mod:`~eigengrad.solvers.factorization`: ``(S + shift I)^-1`` by cholespy or SuperLU.
- :mod:`~eigengrad.solvers.lanczos`: shift-invert Lanczos, with recovery of missed copies.
- :mod:`~eigengrad.solvers.subspace`: Rayleigh-Ritz, preconditioned block corrections.
- :mod:`~eigengrad.solvers.choice`: the solver ``"auto"`` picks, and the argument checks.
- :mod:`~eigengrad.solvers.direct`: single-level solvers of one Gaussian operator.
- :mod:`~eigengrad.solvers.multilevel`: solve on a subsample, prolongate, refine.
- :mod:`~eigengrad.solvers.dispatch`: the basis' entry point.
"""

from .choice import SOLVERS, auto_solver
from .direct import solve_spectrum
from .dispatch import basis_spectrum
from .multilevel import multilevel_spectrum
from .subspace import stiffness_product

__all__ = ["SOLVERS", "auto_solver", "solve_spectrum", "basis_spectrum", "multilevel_spectrum",
           "stiffness_product"]
