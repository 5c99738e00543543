r"""Differentiable system identification of the tendon-glove plant from recorded trials.

Given recorded trials (a `jaxglove.data.Dataset` of the ``sata`` or ``bt`` protocol), fit plant
parameters (``jaxglove.plant.glove.PARAMS``) so that the noise-free simulated sensor signals match the
recorded ones under the recorded commands:

.. math::
   \min_\theta\; C(\theta) = \tfrac12 \sum_{i,t,c} m_{it}
      \Big(\frac{\hat y_c(\theta; u_i)_t - y_{itc}}{s_{itc}}\Big)^2 = \tfrac12 \lVert r(\theta)\rVert^2

over trials ``i`` (vmapped), samples ``t`` (mask ``m`` for padding) and channels ``c`` (tensions,
encoder or potentiometer, current, fingertip force) with a scale ``s_itc`` per sample:
by default the sensor's noise std from the plant's noise model (weighted least squares, the
maximum-likelihood weights), after a prefit with the channel's standard deviation (equal weight per
channel, robust far from the optimum; see `fit`). ``u_i`` are the recorded command and sheath bending of trial ``i``
(`trial_inputs`). The simulator runs with every sensor-noise parameter set to zero and the encoder
read without quantisation (a deterministic model).

Bounds are enforced by reparameterisation: each fitted parameter is a scaled logistic of an
unconstrained coordinate ``z``, ``theta = lo + (hi - lo) sigmoid(z)`` between its ``PARAMS`` bounds.

The residual Jacobian ``J = dr/dz`` ``[m, n]`` is exact, by forward-mode automatic differentiation
through the MJX rollout (`jax.jacfwd`; n parameters are few and residuals many, so forward mode is
also the cheap direction, and it needs no reverse pass through MJX). Solvers:

* ``"lm"``: Levenberg-Marquardt with Marquardt's diagonal scaling ``D = diag(J^T J)`` and Nielsen's
  damping update; each iteration costs one residual-and-Jacobian evaluation (the Jacobian of an
  accepted trial point is reused for the next step);
* ``"gn"``: Gauss-Newton with step halving;
* ``"adam"``: gradient descent with `optax.adam` on ``g = J^T r``.

``starts = K`` starting points (the given initial values and ``K - 1`` random perturbations of them)
are fitted in one vmapped program; the start of lowest cost is kept. Standard errors come from the
Gauss-Newton covariance at the optimum in physical units.

Object parameters (``object_stiffness``, ``object_damping``, ``object_radius``, ``object_span``) belong
to an object, not to the glove: when the fitted trials hold several objects, each object gets its
own entry, labelled ``object_stiffness[O4]``; trials of one object give one plain entry. Parameters
not fitted keep the value the data record (``dataset.meta["plant"]``, the object table
``dataset.meta["objects"]`` and per-trial metadata) or else the variant's defaults.

Modules: ``_data`` (recorded trials -> simulator inputs), ``_problem`` (the least-squares problem and
its programs), ``_solvers`` (`levenberg_marquardt`, `gauss_newton`, `adam`: optax-style ``init`` /
``update`` pairs; `solve`), ``_fit`` (`fit`, statistics, report), ``_recalibrate`` (`recalibrate`,
`finetune`).

Examples:
  >>> from jaxglove import sysid
  >>> res = sysid.fit(ds, ["mu", "tendon_stiffness"], trials=4)  # doctest: +SKIP
  >>> res.params["mu"], res.stderr["mu"]  # doctest: +SKIP

References:
  K. Levenberg, "A method for the solution of certain non-linear problems in least squares",
  Q. Appl. Math. 2, 1944. D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear
  parameters", J. SIAM 11, 1963. H. B. Nielsen, "Damping parameter in Marquardt's method", IMM
  DTU report IMM-REP-1999-05, 1999. J. Nocedal and S. J. Wright, "Numerical Optimization", 2nd ed.,
  Springer 2006, ch. 10 (nonlinear least squares).
"""

from jaxglove.sysid._data import FIXED_PARAMS as FIXED_PARAMS
from jaxglove.sysid._data import NOISE_PARAMS as NOISE_PARAMS
from jaxglove.sysid._data import OBJECT_PARAMS as OBJECT_PARAMS
from jaxglove.sysid._data import RESIDUAL_CHANNELS as RESIDUAL_CHANNELS
from jaxglove.sysid._data import fittable_params as fittable_params
from jaxglove.sysid._data import glove_of as glove_of
from jaxglove.sysid._data import list_params as list_params
from jaxglove.sysid._data import trial_inputs as trial_inputs
from jaxglove.sysid._data import trial_plant as trial_plant
from jaxglove.sysid._fit import FitResult as FitResult
from jaxglove.sysid._fit import covariance as covariance
from jaxglove.sysid._fit import fit as fit
from jaxglove.sysid._fit import fitted_signals as fitted_signals
from jaxglove.sysid._fit import plot_fit as plot_fit
from jaxglove.sysid._fit import sandwich_covariance as sandwich_covariance
from jaxglove.sysid._fit import select_trials as select_trials
from jaxglove.sysid._fit import start_points as start_points
from jaxglove.sysid._fit import write_report as write_report
from jaxglove.sysid._problem import JACOBIANS as JACOBIANS
from jaxglove.sysid._problem import Problem as Problem
from jaxglove.sysid._problem import build_problem as build_problem
from jaxglove.sysid._problem import fd_jacobian as fd_jacobian
from jaxglove.sysid._problem import jacobian_program as jacobian_program
from jaxglove.sysid._problem import residual as residual
from jaxglove.sysid._problem import residual_and_fd_jacobian as residual_and_fd_jacobian
from jaxglove.sysid._problem import residual_and_jacobian as residual_and_jacobian
from jaxglove.sysid._problem import residual_jacobian_program as residual_jacobian_program
from jaxglove.sysid._problem import residual_program as residual_program
from jaxglove.sysid._problem import simulate_problem as simulate_problem
from jaxglove.sysid._problem import to_physical as to_physical
from jaxglove.sysid._problem import to_unconstrained as to_unconstrained
from jaxglove.sysid._recalibrate import FINETUNE_LR_SCALE as FINETUNE_LR_SCALE
from jaxglove.sysid._recalibrate import RECALIBRATION_PARAMS as RECALIBRATION_PARAMS
from jaxglove.sysid._recalibrate import SENSOR_CALIBRATION as SENSOR_CALIBRATION
from jaxglove.sysid._recalibrate import check_recalibrate_out as check_recalibrate_out
from jaxglove.sysid._recalibrate import finetune as finetune
from jaxglove.sysid._recalibrate import fit_stages as fit_stages
from jaxglove.sysid._recalibrate import recalibrate as recalibrate
from jaxglove.sysid._recalibrate import recalibration_params as recalibration_params
from jaxglove.sysid._solvers import METHODS as METHODS
from jaxglove.sysid._solvers import SOLVERS as SOLVERS
from jaxglove.sysid._solvers import AdamState as AdamState
from jaxglove.sysid._solvers import DampedState as DampedState
from jaxglove.sysid._solvers import Oracle as Oracle
from jaxglove.sysid._solvers import Solution as Solution
from jaxglove.sysid._solvers import Solver as Solver
from jaxglove.sysid._solvers import SolveTrace as SolveTrace
from jaxglove.sysid._solvers import adam as adam
from jaxglove.sysid._solvers import gauss_newton as gauss_newton
from jaxglove.sysid._solvers import levenberg_marquardt as levenberg_marquardt
from jaxglove.sysid._solvers import lm_step as lm_step
from jaxglove.sysid._solvers import make_oracle as make_oracle
from jaxglove.sysid._solvers import make_solver as make_solver
from jaxglove.sysid._solvers import solve as solve

__all__ = [
    "FINETUNE_LR_SCALE",
    "FIXED_PARAMS",
    "JACOBIANS",
    "METHODS",
    "NOISE_PARAMS",
    "OBJECT_PARAMS",
    "RECALIBRATION_PARAMS",
    "RESIDUAL_CHANNELS",
    "SENSOR_CALIBRATION",
    "SOLVERS",
    "AdamState",
    "DampedState",
    "FitResult",
    "Oracle",
    "Problem",
    "Solution",
    "SolveTrace",
    "Solver",
    "adam",
    "build_problem",
    "check_recalibrate_out",
    "covariance",
    "fd_jacobian",
    "finetune",
    "fit",
    "fit_stages",
    "fittable_params",
    "fitted_signals",
    "gauss_newton",
    "glove_of",
    "jacobian_program",
    "levenberg_marquardt",
    "list_params",
    "lm_step",
    "make_oracle",
    "make_solver",
    "plot_fit",
    "recalibrate",
    "recalibration_params",
    "residual",
    "residual_and_fd_jacobian",
    "residual_and_jacobian",
    "residual_jacobian_program",
    "residual_program",
    "sandwich_covariance",
    "select_trials",
    "simulate_problem",
    "solve",
    "start_points",
    "to_physical",
    "to_unconstrained",
    "trial_inputs",
    "trial_plant",
    "write_report",
]
