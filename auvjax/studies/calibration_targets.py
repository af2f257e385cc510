"""The seed's figures the calibration fits, and AUViking's estimated coefficients it may move.

``model.md`` lists the numbers of the reference vehicle (``auviking``) that are estimates, not
measurements: net buoyancy, the height of the centre of buoyancy (CB), the thrusters'
lateral position, the blade map's CLmax and CDmax, the duct length, gamma and dbeta, and the
rotational drag K. The seed reports what its own simulation of three manoeuvres gave
(model.md, "What the seed reports"). This module states both sides of the calibration
(:mod:`auvjax.studies.calibration` runs it): the figures as feature targets
(:data:`TARGETS`, each quoted with its source, :mod:`identification.features`), the estimates
with physically plausible bounds (:data:`UNKNOWNS`, each with its justification), which of
them are fitted (:data:`FITTED`) and why the rest are not, and the four runs (dive; surge with
the fore-plane CP 1 in and 2 in above the CG; turn).

- The targets cannot separate all the unknowns (duct length and gamma enter only as
  K3 = rho A L gamma, which only sets the brief thrust lag the seed gives no number for;
  dbeta, CLmax and CDmax are three ways to set two numbers, the thrust and current at 12 V;
  nothing quantitative constrains roll or pitch damping). So a modest set is fitted
  (:data:`FITTED`), the rest keep their estimates, each with the reason.
- Three of the seed's figures cannot be fitted with the others (:data:`TARGETS`,
  ``fitted=False``, each with the reason): 77 W (no operating point of the seed's motor gives
  77 W of shaft power at 12 V, and its electrical power at 14 A is 168 W; :func:`motor_figures`),
  14 N per thruster in surge (with the seed's drag, which is not an estimate here, 2 x 14 N
  balances drag at 0.9 m/s, not 0.7), and the turn's 0.1 m/s top speed (it pulls the thrust at
  3 V below what the dive and surge imply).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auvjax.fields import expand_paths, get_value
from auvjax.scenarios import BUILTIN as SCENARIOS
from auvjax.thruster import motor_constants
from auvjax.vehicle import Vehicle
from identification.features import Run, Target

__all__ = [
    "CP_1IN",
    "CP_2IN",
    "SOURCE",
    "SeedTarget",
    "Unknown",
    "TARGETS",
    "UNKNOWNS",
    "FITTED",
    "TIES",
    "LINKS",
    "runs",
    "targets",
    "motor_figures",
    "unknown_paths",
    "unknown_value",
]

CP_1IN = -0.0254  # fore-plane CP 1 in above the CG [m] (z down): the shipped value
CP_2IN = -0.0508  # 2 in above: the seed's second surge case
SOURCE = "model.md 'What the seed reports' (seed report, Test Cases 1-3)"


@dataclass(frozen=True)
class SeedTarget:
    """One of the seed's reported figures as a feature target.

    Attributes:
        target: the :class:`identification.features.Target` (tolerance 10% of the value).
        label: how the table names it.
        quote: the seed's words (model.md's table and the report's Test Cases).
        fitted: whether the calibration fits it by default.
        reason: why not, when it is not.
    """

    target: Target
    label: str
    quote: str
    fitted: bool = True
    reason: str = ""


def _t(name, run, feature, value, label, quote, fitted=True, reason="") -> SeedTarget:
    return SeedTarget(Target(name, run, feature, value, 0.1 * abs(value), SOURCE), label, quote,
                      fitted, reason)


TARGETS: tuple[SeedTarget, ...] = (
    _t("dive_depth", "dive", "depth_change", 6.0, "depth after 30 s [m]",
       "In 30 seconds it dives 6 m"),
    _t("dive_descent", "dive", "final:zdot", 0.25, "steady descent rate [m/s]",
       "attains a constant velocity of about 0.25 m/s"),
    _t("dive_current", "dive", "final:current3", 14.0, "motor current [A]",
       "the motors are drawing about 14 amps"),
    _t("dive_power", "dive", "final:power_shaft3", 77.0, "motor power [W] (shaft)",
       "At full speed, the motors consume 77 Watts", False,
       "no operating point of the seed's motor (K1, K2, Kh of its Table 1, not estimates) "
       "gives it: shaft power I (V - Ra I) peaks at V^2 / (4 Ra) at 12 V, below 77 W, and "
       "at 14 A the electrical power V I is 168 W; the shaft power follows from the current "
       "alone, so it adds nothing the current target does not"),
    _t("surge_thrust", "surge", "final:thrust1", 14.0, "steady thrust per thruster [N]",
       "The steady state thrust is about 14N for each thruster", False,
       "inconsistent with the seed's own speed: with its drag (Cd 1.07, A_x = W H, not "
       "estimates here) 2 x 14 N balances drag at about 0.9 m/s, while 0.7 m/s takes "
       "2 x 8.5 N; the dive's 0.25 m/s says the same (about 9 N at 12 V)"),
    _t("surge_top_speed", "surge", "top_speed", 0.7, "top speed [m/s]",
       "It reaches a top speed of about .7m/s"),
    _t("surge_distance", "surge", "distance", 18.0, "distance in 30 s [m]",
       "travels 18m in 30 seconds"),
    _t("surge_rise", "surge", "rise", 0.6, "rise, fore CP 1 in above the CG [m]",
       "rises ... about 0.6m in the first case"),
    _t("surge_2in_rise", "surge_2in", "rise", 1.2, "rise, fore CP 2 in above the CG [m]",
       "the vehicle rises 1.2 m in the second case"),
    _t("turn_top_speed", "turn", "top_speed", 0.1, "top speed [m/s]",
       "the vehicle reaches a top speed of .1 m/s", False,
       "conflicts with the dive and surge figures: the turn's speed is set by the thrust at "
       "3 V, which the map fitted to the 12-V figures fixes (motor constants are not "
       "estimates); fitting it as well lowers all thrust and misses the dive and surge"),
    _t("turn_yaw", "turn", "yaw_change", 2.0 * math.pi, "yaw change in 15 s [rad]",
       "the vehicle orientation about the z-axis changes by 2 pi (nearly a full turn)"),
)


@dataclass(frozen=True)
class Unknown:
    """An estimated coefficient of ``model.md`` and how the calibration treats it.

    Attributes:
        name: the parameter (a scalar path, or a glob tied to one value).
        label: what it is.
        bounds: physically plausible (lower, upper) for the fit, in the path's units.
        justification: why those bounds.
        fitted: whether :data:`FITTED` includes it.
        reason: why not, when it is not.
    """

    name: str
    label: str
    bounds: tuple[float, float]
    justification: str
    fitted: bool
    reason: str = ""
    step: float | None = None  # change the sensitivity table uses (default 10% of the value)


_W = 32.0 * 9.81  # the reference weight m g [N]; buoyancy bounds are relative to it

UNKNOWNS: tuple[Unknown, ...] = (
    Unknown(
        "body.buoyancy", "buoyancy B [N] (net B - W)", (_W - 5.0, _W + 10.0),
        "B - W from -5 N to +10 N (-1.6% to +3.2% of the weight, about -0.5 to +1 kg of "
        "trim): a vehicle trimmed for pool tests is within a kilogram of neutral, usually "
        "slightly positive so that it surfaces when it stops", True, step=1.0),
    Unknown(
        "body.center_of_buoyancy[2]", "CB height, z of r_B [m] (negative: above the CG)",
        (-0.06, -0.005),
        "CB 5 mm to 60 mm above the CG: the CB is the centroid of the displaced volume "
        "(near mid-height of the 0.146 m hull), the CG lies below it because the batteries "
        "and electronics sit under the shell (seed); more than 0.06 m (0.4 H) would put the "
        "CG on the bottom plate, less than 5 mm would leave pitch and roll barely stable",
        True),
    Unknown(
        "thrusters.port.position[1]", "horizontal thrusters' lateral position y [m] "
        "(starboard mirrored)", (-0.30, -0.15),
        "axis 0.15 m to 0.30 m from the centre line: the thrusters sit on the sides of the "
        "0.445 m wide hull (seed Fig. 4), a ducted 3 in propeller (outer radius about "
        "0.045 m) inside the hull's side at 0.18 m or outboard at 0.27 m, with a margin",
        False,
        "only the turn constrains it, through the yaw moment y T that rotational drag K_r "
        "balances: with the turn's yaw change alone y and K_r are one number, and only the "
        "turn's top speed (not fitted) separates them; K_r, the cruder estimate, is fitted"),
    Unknown(
        "thrusters.*.cl_max", "blade map CLmax (all thrusters)", (0.1, 1.5),
        "the map's lift is referred to the duct area pi R^2, so CLmax is a blade section's "
        "peak lift coefficient (about 1 to 1.5) times the blade area ratio (0.3 to 1 for "
        "small 3- and 4-bladed propellers)", True),
    Unknown(
        "thrusters.*.cd_max", "blade map CDmax (all thrusters)", (0.1, 1.5),
        "a blade section's drag coefficient broadside (1.2 to 2, flat plate) times the same "
        "blade area ratio", True),
    Unknown(
        "thrusters.*.duct_length", "duct length L [m]", (0.05, 0.20),
        "a 3 in propeller's duct is 0.5 to 2 diameters long", False,
        "enters only as K3 = rho A L gamma (with gamma), which sets only how fast the duct "
        "flow follows the propeller: the brief thrust lag, for which the seed gives no "
        "number (sensitivity of every figure: below 0.05 tolerances per unit change)"),
    Unknown(
        "thrusters.*.gamma", "duct inertia factor gamma", (0.2, 5.0),
        "an O(1) correction to the duct's fluid inertia (Healey et al.)", False,
        "as the duct length: only K3 = rho A L gamma, only the thrust lag"),
    Unknown(
        "thrusters.*.dbeta", "duct momentum factor dbeta", (0.2, 5.0),
        "an O(1) momentum-flux coefficient (Healey et al.)", False,
        "with CLmax and CDmax three coefficients set two numbers, the thrust and the current "
        "at 12 V; fitted together they are correlated above 0.98, so dbeta keeps its "
        "placeholder 1.0 and CLmax, CDmax absorb the difference"),
    Unknown(
        "drag.rotational[0]", "roll drag K_p [N m s^2]", (0.972 / 3, 3 * 0.972),
        "a factor 3 either way of eq. (15)'s estimate (see K_r)", False,
        "no quantitative target: the seed's turn reports only 'slight' roll"),
    Unknown(
        "drag.rotational[1]", "pitch drag K_q [N m s^2]", (1.811 / 3, 3 * 1.811),
        "a factor 3 either way of eq. (15)'s estimate (see K_r)", False,
        "only the surge's pitch oscillation damping depends on it, which the seed describes "
        "without a number; the rises hardly do (sensitivity below 0.2 tolerances)"),
    Unknown(
        "drag.rotational[2]", "yaw drag K_r [N m s^2]", (0.4499 / 3, 3 * 0.4499),
        "a factor 3 either way of eq. (15)'s estimate: it uses 2D rectangular-cylinder "
        "coefficients (0.9 to 2.7 over the aspect ratios), counts only the 4 leading half "
        "faces, and ignores 3D end effects and the appendages (thrusters, ducts)", True),
)

FITTED = tuple(u.name for u in UNKNOWNS if u.fitted)
TIES = tuple(u.name for u in UNKNOWNS if "*" in u.name)
# The starboard thruster mirrors the port one whenever the port's lateral position moves.
LINKS = {"thrusters.starboard.position[1]": ("thrusters.port.position[1]", -1.0)}


def runs() -> list[Run]:
    """The seed's four runs: dive, surge with the fore CP 1 in and 2 in above the CG, turn."""
    return [
        Run("dive", SCENARIOS["dive"]),
        Run("surge", SCENARIOS["surge"], {"drag.cp_pos[0][2]": CP_1IN}),
        Run("surge_2in", SCENARIOS["surge"], {"drag.cp_pos[0][2]": CP_2IN}),
        Run("turn", SCENARIOS["turn"]),
    ]


def targets() -> list[Target]:
    """Every seed target (fitted or not), in :data:`TARGETS` order."""
    return [s.target for s in TARGETS]


def motor_figures(vehicle: Vehicle, k: int, volts: float, current: float) -> dict[str, float]:
    """Shaft and electrical power of thruster k's motor at a current (model.md's motor).

    Returns: Ra [ohm], shaft power I (V - Ra I) [W], electrical V I [W], and the largest
    shaft power at this voltage V^2 / (4 Ra) [W], at I = V / (2 Ra) [A].
    """
    _, _, Ra = motor_constants(vehicle.thrusters[k])
    Ra = float(Ra)
    return dict(Ra=Ra, shaft=current * (volts - Ra * current), electrical=volts * current,
                shaft_max=volts**2 / (4.0 * Ra), current_at_max=volts / (2.0 * Ra))


def unknown_paths(vehicle: Vehicle) -> dict[str, list[str]]:
    """{unknown name: its scalar paths} for a vehicle."""
    return {u.name: expand_paths(vehicle, u.name) for u in UNKNOWNS}


def unknown_value(vehicle: Vehicle, name: str) -> float:
    """An unknown's value (a tied glob: the mean of its matches)."""
    return float(np.mean([float(get_value(vehicle, p)) for p in expand_paths(vehicle, name)]))
