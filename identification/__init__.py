"""identification: fit vehicle and thruster coefficients to tank and bench logs.

The simulator is differentiable, so the coefficients that make it match a record are found by
gradient-based least squares through it, with their uncertainty:

- :mod:`.logs`: the log CSV reader (``formats.md``), every problem caught before any compute
  (re-exported from :mod:`auvjax.logreader` and its neighbours, which own the format);
- :mod:`.parameters`: free parameters by vehicle path, ties, bounds by reparameterisation
  (:mod:`auvjax.transforms`);
- :mod:`.settings`, :mod:`.models`, :mod:`.pieces`, :mod:`.residuals`, :mod:`.objective`: how
  the logs are simulated, the model adapters, the logs cut into pieces, the traced residuals
  (each log simulated with its own inputs, compared at its samples, weighted by noise) and
  their forward-mode Jacobian, and :class:`FitProblem` that compiles them, single or multiple
  shooting;
- :mod:`.fit`: :func:`fit`, the strategy, on the optimisers of :mod:`auvjax.optimize`
  (Levenberg-Marquardt, BFGS); :mod:`.noise` the noise estimates and channel checks;
  :mod:`.fit_statistics` and :mod:`.statistics` standard errors, correlations,
  identifiability and fit quality;
- :mod:`.predict`: open-loop prediction of a log a model was not fitted to;
- :mod:`.report`, :mod:`.plots`: ``fit.json``, the fitted vehicle TOML, figures;
- :mod:`.synthetic`: noisy, gappy, multi-rate logs from a known vehicle, for tests and studies;
- :mod:`.steady`: steady-state bench sheets (published thruster data) fitted through the
  thruster's equilibrium, with an ESC and reverse blade coefficients;
- :mod:`.features`, :mod:`.feature_fit`: feature targets, scalar figures of simulated runs
  ("dives 6 m in 30 s") with tolerances, fitted by the same Levenberg-Marquardt
  (:func:`fit_features`), and the sensitivity of each figure to each candidate parameter
  (:func:`sensitivity`).

Typical use::

    import jax; jax.config.update("jax_enable_x64", True)
    from auvjax import load_vehicle
    from identification import read_log, fit

    vehicle = load_vehicle("auviking")
    logs = [read_log(p, vehicle) for p in ("dive.csv", "surge.csv")]
    result = fit(vehicle, logs, "drag.cd,thrusters.*.dbeta")  # robust defaults
    print(result.converged, result.misfit)
    for e in result.estimates:
        print(e.name, e.value, e.std_error, e.identifiable)

The command line is ``auvjax fit`` (and ``auvjax make-logs`` for synthetic logs).
"""

from auvjax.optimize import OptimizeResult, bfgs, levenberg_marquardt
from identification.feature_fit import FeatureFitResult, fit_features, sensitivity
from identification.features import FeatureError, Run, Target
from identification.fit import FitResult, StateEstimate, fit, truth_comparison
from identification.fit_statistics import ChannelFit, fit_quality
from identification.logs import Log, LogError, read_log
from identification.noise import noise_from_data
from identification.objective import FitProblem
from identification.parameters import FreeParameter, ParameterSpace
from identification.settings import FitSetupError, Settings
from identification.statistics import ParameterEstimate

__all__ = [
    "fit",
    "FitResult",
    "ParameterEstimate",
    "StateEstimate",
    "ChannelFit",
    "fit_quality",
    "noise_from_data",
    "truth_comparison",
    "Log",
    "LogError",
    "read_log",
    "FitProblem",
    "Settings",
    "FitSetupError",
    "OptimizeResult",
    "bfgs",
    "levenberg_marquardt",
    "FreeParameter",
    "ParameterSpace",
    "fit_features",
    "sensitivity",
    "FeatureFitResult",
    "FeatureError",
    "Run",
    "Target",
]
