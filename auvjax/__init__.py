"""auvjax: a differentiable JAX simulator of the AUViking underwater vehicle.

The model is the seed report's (shared/reference/model.md): a 6-DOF rigid body in Bryant
angles with strip-theory added mass, translational drag at the faces' centres of pressure,
rotational drag, restoring forces and Healey four-quadrant thrusters.

Typical use::

    import jax; jax.config.update("jax_enable_x64", True)
    import auvjax
    auvjax.configure_xla()  # XLA's loop folding, before any JAX work (import changes nothing)
    vehicle = auvjax.load_vehicle("auviking")
    sc = auvjax.BUILTIN_SCENARIOS["surge"]
    traj = auvjax.simulate(vehicle, sc.profile(vehicle), sc.duration, sc.dt, sc.output_dt)
    out = auvjax.outputs(vehicle, traj)       # u, v, w, thrust1, current1, ...
"""

__version__ = "0.1.0"

from auvjax import (  # noqa: E402
    hull,
    state,
    xla,  # noqa: F401 - public: auvjax.xla.configure, unfold_loops
)
from auvjax.dynamics import state_derivative
from auvjax.errors import UserError
from auvjax.fields import batch_vehicle, expand_paths, get_value, set_values
from auvjax.hull import estimate_vehicle
from auvjax.inputs import InputError, VoltageProfile
from auvjax.integrate import Trajectory, rollout, simulate, step
from auvjax.postprocess import outputs, summary
from auvjax.rollouts import SimulationError, Status
from auvjax.runs import stage_voltages
from auvjax.scenarios import BUILTIN as BUILTIN_SCENARIOS
from auvjax.scenarios import Scenario, ScenarioError, get_scenario, load_scenario
from auvjax.solvers import ARK436L2SA, RK4, Tableau, rk_step
from auvjax.stepsize import StepChoice, StepError, choose_step
from auvjax.vehicle import Vehicle, VehicleError
from auvjax.vehicle_file import dump_vehicle, load_vehicle, save_vehicle
from auvjax.xla import configure as configure_xla  # call before any JAX work (auvjax.xla)

__all__ = [
    "__version__",
    "configure_xla",
    "state",
    "hull",
    "estimate_vehicle",
    "state_derivative",
    "UserError",
    "InputError",
    "VoltageProfile",
    "SimulationError",
    "Status",
    "Trajectory",
    "rk_step",
    "Tableau",
    "RK4",
    "ARK436L2SA",
    "choose_step",
    "StepChoice",
    "StepError",
    "rollout",
    "simulate",
    "stage_voltages",
    "step",
    "outputs",
    "summary",
    "BUILTIN_SCENARIOS",
    "Scenario",
    "ScenarioError",
    "get_scenario",
    "load_scenario",
    "Vehicle",
    "VehicleError",
    "batch_vehicle",
    "dump_vehicle",
    "expand_paths",
    "get_value",
    "load_vehicle",
    "save_vehicle",
    "set_values",
]
