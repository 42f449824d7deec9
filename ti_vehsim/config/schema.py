"""Validated, YAML-facing specifications (``*Spec``) of vehicles and scenes.

Everything is SI (m, kg, s, N, rad) except where a key says otherwise in its name
(``*_rpm``, ``*_deg``, ``*_deg_s``). Unit conversion happens once, when a spec is turned into
device parameters (each subsystem's ``params`` in ``ti_vehsim.model``). Every model is strict: unknown keys, wrong
types and physically impossible values are rejected with a message naming the key.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Callable, Literal, Optional, Union

import numpy as np

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from ..metrics import ALL_METRICS, DEFAULT_METRICS
from ..track.spec import TrackSpec

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]

# Physical bounds of a scene: what the engine is built for. Inside them no accepted input can
# make a run's step budget, a look-ahead or a path index overflow (a runaway vehicle is flagged by
# the checks, not carried on).
MAX_SPEED = 150.0  # m/s (540 km/h): limits.max_speed and every speed a scene asks for
MAX_TIME = 7200.0  # s: limits.max_time (two hours)
MIN_DT, MAX_DT = 1e-5, 0.02  # s
MAX_STEPS = 20_000_000  # max_time / dt: the step budget of one run
MAX_DISTANCE = 1e6  # m: positions and distances a scene names (1000 km)
MAX_LAPS = 1000
MAX_TORQUE_POINTS = 32  # the engine's torque table (ti_vehsim.model.powertrain.MAX_TABLE)
MAX_TIMING_LINES = 128  # sector and lap split times of one run (ti_vehsim.model.path.MAX_SPLITS)


def cross_checks(*checks: tuple[Callable[[Any], Any], Callable[[Any], str]]) -> Callable:
    """An "after" model validator made of checks across fields, each a pair (``bad``, ``message``):
    ``bad(spec)`` is true where the check fails, ``message(spec)`` is its error. Every ``bad`` is
    written with elementwise operations (numpy's, no ``and``/``not``/``min``), so it answers for one
    spec and, as an array, for a spec seen over a sweep chunk's lanes (``config.lanes``), which checks
    the chunk in one call instead of once per lane; ``lanes_bad`` is that call."""
    def validate(self):
        for bad, message in checks:
            if bad(self):
                raise ValueError(message(self))
        return self

    def lanes_bad(view):
        out = False
        for bad, _message in checks:
            out = np.logical_or(out, bad(view))
        return out

    validate.lanes_bad = lanes_bad
    return validate


def _range(lo: float, hi: float) -> Any:
    return Annotated[float, Field(ge=lo, le=hi, allow_inf_nan=False)]


def _above(lo: float, hi: float) -> Any:
    return Annotated[float, Field(gt=lo, le=hi, allow_inf_nan=False)]


Name = Annotated[str, Field(max_length=100)]
Text = Annotated[str, Field(max_length=10_000)]
FileName = Annotated[str, Field(max_length=4096)]
Speed = _range(0.0, MAX_SPEED)
Position = _range(-MAX_DISTANCE, MAX_DISTANCE)
Distance = _range(0.0, MAX_DISTANCE)
Duration = _above(0.0, MAX_TIME)
Angle90 = _range(-90.0, 90.0)
Angle180 = _above(0.0, 180.0)


class Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


# --------------------------------------------------------------------------------------------
# Vehicle
# --------------------------------------------------------------------------------------------
class MassSpec(Spec):
    sprung: PositiveFloat = Field(description="sprung mass without the driver [kg]")
    driver: NonNegativeFloat = Field(description="driver mass, added to the sprung mass at the CG [kg]")
    unsprung_front: PositiveFloat = Field(description="unsprung mass of one front corner [kg]")
    unsprung_rear: PositiveFloat = Field(description="unsprung mass of one rear corner [kg]")
    fuel: NonNegativeFloat = Field(0.0, description="fuel on board at the start, at the CG [kg]")


class CGSpec(Spec):
    x: PositiveFloat = Field(description="distance of the CG behind the front axle [m]")
    y: FiniteFloat = Field(0.0, description="lateral CG offset, positive to the left [m]")
    z: PositiveFloat = Field(description="CG height above the ground at static ride height [m]")


class GeometrySpec(Spec):
    wheelbase: PositiveFloat
    track_front: PositiveFloat
    track_rear: PositiveFloat


class InertiaSpec(Spec):
    roll: PositiveFloat = Field(description="sprung-mass roll inertia about the CG [kg m^2]")
    pitch: PositiveFloat = Field(description="sprung-mass pitch inertia about the CG [kg m^2]")
    yaw: PositiveFloat = Field(description="whole-vehicle yaw inertia about the CG [kg m^2]")


class AxleSuspensionSpec(Spec):
    spring_rate: PositiveFloat = Field(description="wheel rate of one corner [N/m]")
    damping: NonNegativeFloat = Field(description="damping at the wheel of one corner [N s/m]")
    roll_centre_height: _range(-0.3, 1.0) = Field(
        0.0, description="kinematic roll centre above the ground at static ride height: the share of the "
        "lateral load transfer that goes through the links (geometric) rather than the springs [m]")
    anti_roll_bar: _range(0.0, 1e6) = Field(
        0.0, description="roll stiffness of the axle's anti-roll bar at the wheels [N m/rad] (1 N m/deg = 57.3)")
    static_camber_deg: _range(-10.0, 10.0) = Field(
        0.0, description="camber at static ride height, negative = top of the wheel leaning in [deg]")
    camber_roll: _range(-1.0, 2.0) = Field(
        0.0, description="camber change to the road per unit body roll, in the roll's direction (1: the "
        "wheels lean with the body, 0: they stay upright; double wishbones 0.5-0.8) [-]")
    camber_bump: _range(-20.0, 20.0) = Field(
        0.0, description="camber change per metre of the axle's mean suspension compression (heave), "
        "negative = more negative camber in bump [rad/m]")
    toe_deg: _range(-5.0, 5.0) = Field(0.0, description="static toe of each wheel, toe-in + [deg]")
    roll_steer: _range(-1.0, 1.0) = Field(
        0.0, description="steer of the axle's wheels per unit body roll, to the left + per left side up + [-]")
    bump_steer: _range(-10.0, 10.0) = Field(
        0.0, description="toe-in of a wheel per metre of its suspension compression [rad/m]")


class SuspensionSpec(Spec):
    front: AxleSuspensionSpec
    rear: AxleSuspensionSpec
    anti_dive: _range(0.0, 1.5) = Field(
        0.0, description="share of the braking load transfer the front links carry (1 = 100 % anti-dive)")
    anti_squat: _range(0.0, 1.5) = Field(
        0.0, description="share of the traction load transfer the rear links carry (1 = 100 % anti-squat)")


class TyreBaseSpec(Spec):
    vertical_stiffness: PositiveFloat = Field(description="[N/m]")
    vertical_damping: NonNegativeFloat = Field(description="[N s/m]")
    loaded_radius: PositiveFloat = Field(description="rolling radius [m]")
    wheel_inertia: PositiveFloat = Field(description="spin inertia of one wheel [kg m^2]")
    bearing_friction: NonNegativeFloat = Field(0.4, description="Coulomb bearing friction torque [N m]")
    tcc: PositiveFloat = Field(description="tyre correction constant: scales the grip of the force model")
    rolling_resistance: Annotated[float, Field(ge=0, le=0.2, allow_inf_nan=False)] = Field(
        0.0, description="rolling resistance coefficient: resisting force / tyre load at low speed")
    rolling_resistance_speed: Annotated[float, Field(ge=0, le=1e-3, allow_inf_nan=False)] = Field(
        0.0, description="speed term of the rolling resistance: coefficient = c0 + this x v^2 [s^2/m^2]")
    camber_stiffness: _range(0.0, 5.0) = Field(
        0.0, description="camber thrust per unit load per radian of inclination, Fy = this x Fz x camber [1/rad]")
    camber_grip_loss: _range(0.0, 100.0) = Field(
        0.0, description="lateral force scaled by (1 - this x camber^2) [1/rad^2]")
    relaxation_length: Annotated[float, Field(ge=0, le=5.0, allow_inf_nan=False)] = Field(
        0.0, description="lateral relaxation length: the lateral slip follows its steady value with the lag "
        "d(slip)/dt = (V / length)(slip_ss - slip); 0 = an instant tyre [m]")


class ThesisTyreSpec(TyreBaseSpec):
    """Erwood's empirical Hoosier R25B fit (peak force vs load, normalised force vs slip)."""

    model: Literal["thesis_hoosier"]
    sliding_ratio: Fraction = Field(
        0.7, description="floor of the normalised force at large slip (beyond the ±12.5° data)"
    )


class MagicFormulaTyreSpec(TyreBaseSpec):
    """Pacejka Magic Formula (pure slip) with linear load sensitivity of friction."""

    model: Literal["magic_formula"]
    mu_x: PositiveFloat
    mu_y: PositiveFloat
    load_sensitivity: Annotated[float, Field(gt=-1.0, le=0.5, allow_inf_nan=False)] = Field(
        description="d(mu)/mu per unit (Fz - Fz0)/Fz0 (negative: grip coefficient falls with load)"
    )
    nominal_load: PositiveFloat = Field(description="Fz0 [N]")
    b_x: PositiveFloat
    c_x: PositiveFloat
    e_x: Annotated[float, Field(le=1.0, allow_inf_nan=False)]
    b_y: PositiveFloat
    c_y: PositiveFloat
    e_y: Annotated[float, Field(le=1.0, allow_inf_nan=False)]


TyreSpec = Annotated[Union[ThesisTyreSpec, MagicFormulaTyreSpec], Field(discriminator="model")]


class TorqueCurveSpec(Spec):
    rpm: list[NonNegativeFloat] = Field(min_length=2, max_length=MAX_TORQUE_POINTS)
    torque: list[NonNegativeFloat] = Field(min_length=2, max_length=MAX_TORQUE_POINTS,
                                           description="full-throttle torque [N m]")

    @model_validator(mode="after")
    def _check(self) -> "TorqueCurveSpec":
        if len(self.rpm) != len(self.torque):
            raise ValueError(
                f"rpm and torque need the same number of points (got {len(self.rpm)} and {len(self.torque)})"
            )
        for i in range(1, len(self.rpm)):
            if not self.rpm[i] > self.rpm[i - 1]:
                raise ValueError(
                    f"rpm must increase strictly; rpm[{i}] = {self.rpm[i]} follows {self.rpm[i - 1]}"
                )
        return self


class DifferentialSpec(Spec):
    """How the driven wheels share the drive: ``open`` (equal torque; the engine and gearbox inertia
    on the mean driven-wheel speed), ``spool`` (the driven wheels locked together), ``clutch_pack``
    (a limited-slip differential: the clutches pass torque from the faster to the slower wheel, up to
    a locking torque ``preload + locking x |input torque|``, with its own locking on drive and on coast)
    or ``torque_bias`` (a Torsen-type: the slower wheel gets at most ``torque_bias_ratio`` times the
    faster wheel's torque)."""

    type: Literal["open", "spool", "clutch_pack", "torque_bias"] = "open"
    preload: Annotated[float, Field(ge=0, le=1e4, allow_inf_nan=False)] = Field(
        0.0, description="clutch_pack: locking torque at zero input torque, as the difference between the "
        "two driven wheels' torques [N m]")
    locking_drive: Fraction = Field(
        0.0, description="clutch_pack on drive: locking torque per unit of input torque, (T_slow - T_fast) / T_in")
    locking_coast: Fraction = Field(
        0.0, description="clutch_pack on coast (negative input torque): the same on the overrun")
    torque_bias_ratio: Optional[_range(1.0, 100.0)] = Field(
        None, description="torque_bias: the most the slower wheel's torque may be, in multiples of the faster's")

    @model_validator(mode="after")
    def _keys_of_the_type(self) -> "DifferentialSpec":
        clutch = [k for k in ("preload", "locking_drive", "locking_coast") if k in self.model_fields_set]
        if clutch and self.type != "clutch_pack":
            raise ValueError(f"{', '.join(clutch)}: only for a clutch_pack differential (type is {self.type})")
        if self.type == "torque_bias" and self.torque_bias_ratio is None:
            raise ValueError("a torque_bias differential needs torque_bias_ratio (T_slow / T_fast, >= 1)")
        if self.torque_bias_ratio is not None and self.type != "torque_bias":
            raise ValueError(f"torque_bias_ratio: only a torque_bias differential has it (type is {self.type})")
        return self


class MotorSpec(Spec):
    """One traction motor's torque-speed envelope: constant torque up to the base speed, constant power
    above it (``power = peak_torque x base speed``: give one of the two), nothing at ``max_speed_rpm``."""

    peak_torque: PositiveFloat = Field(description="peak torque of one motor [N m]")
    power: Optional[PositiveFloat] = Field(None, description="peak power of one motor [W] (or give base_speed_rpm)")
    base_speed_rpm: Optional[PositiveFloat] = Field(
        None, description="end of the constant-torque range [rpm] (or give power)")
    max_speed_rpm: PositiveFloat = Field(description="no torque at or above this motor speed [rpm]")
    inertia: NonNegativeFloat = Field(0.0, description="rotor inertia of one motor [kg m^2]")
    efficiency: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = Field(
        description="motor and inverter efficiency, battery terminals to shaft (and back when regenerating)")

    @model_validator(mode="after")
    def _power_or_base(self) -> "MotorSpec":
        if (self.power is None) == (self.base_speed_rpm is None):
            raise ValueError("give exactly one of power and base_speed_rpm (power = peak_torque x base speed)")
        if self.base_speed() >= self.max_speed_rpm * math.pi / 30.0:
            raise ValueError(f"the base speed ({self.base_speed() * 30.0 / math.pi:.6g} rpm) must be below "
                             f"max_speed_rpm ({self.max_speed_rpm:g})")
        return self

    def base_speed(self) -> float:
        """End of the constant-torque range [rad/s]."""
        if self.base_speed_rpm is not None:
            return self.base_speed_rpm * math.pi / 30.0
        return self.power / self.peak_torque

    def peak_power(self) -> float:
        """[W]"""
        return self.power if self.power is not None else self.peak_torque * self.base_speed()


class RegenSpec(Spec):
    """Regenerative braking: the driven wheels' share of the brake demand (the brake bias kept) is
    taken by the motors first, up to these limits; the friction brakes give the rest."""

    max_torque: NonNegativeFloat = Field(description="largest braking torque of one motor [N m]")
    max_power: NonNegativeFloat = Field(description="largest charging power at the accumulator [W]")
    min_speed: _range(0.0, 100.0) = Field(
        2.0, description="regeneration fades out linearly below this wheel speed [m/s]")


class TorqueVectoringSpec(Spec):
    """One motor per wheel: a yaw-rate controller moves torque across each axle. Reference yaw rate of
    the linear single-track model ``r = v delta / (L + K v^2)``, capped at ``mu g / v``."""

    gain: NonNegativeFloat = Field(description="yaw moment per unit yaw-rate error [N m s/rad]")
    max_yaw_moment: NonNegativeFloat = Field(description="largest yaw moment it asks for [N m]")
    reference_understeer_deg_per_g: _range(-10.0, 10.0) = Field(
        0.0, description="understeer gradient K of the reference car [deg/g] (0: neutral steer)")
    reference_mu: _above(0.0, 5.0) = Field(1.5, description="the reference yaw rate is capped at mu g / v")


class AccumulatorSpec(Spec):
    """The traction battery: energy-based state of charge, open-circuit voltage linear in it, a series
    resistance (I^2 R loss, terminal voltage sag) and a voltage floor the discharge power is held above."""

    capacity_kwh: _above(0.0, 1000.0) = Field(description="usable energy at the open-circuit voltage [kWh]")
    voltage_full: PositiveFloat = Field(description="open-circuit voltage at full charge [V]")
    voltage_empty: PositiveFloat = Field(description="open-circuit voltage at zero charge [V]")
    resistance: NonNegativeFloat = Field(description="internal (series) resistance of the pack [ohm]")
    min_voltage: PositiveFloat = Field(description="terminal voltage floor: discharge power is derated to hold it [V]")
    initial_soc: _above(0.0, 1.0) = Field(1.0, description="state of charge at the start")

    @model_validator(mode="after")
    def _voltages(self) -> "AccumulatorSpec":
        if not self.voltage_empty < self.voltage_full:
            raise ValueError(f"voltage_empty ({self.voltage_empty:g} V) must be below voltage_full ({self.voltage_full:g} V)")
        if not self.min_voltage < self.voltage_full:
            raise ValueError(f"min_voltage ({self.min_voltage:g} V) must be below voltage_full ({self.voltage_full:g} V)")
        return self


class ElectricSpec(Spec):
    """An electric powertrain (``powertrain.type: electric``): the motors and their layout, the
    accumulator, the rules' power cap, regeneration and torque vectoring."""

    layout: Literal["axle", "per_wheel"] = Field(
        description="axle: one motor driving the driven axle(s) through the differential; per_wheel: one "
        "motor per driven wheel (2 on one axle, 4 with driven_axle: all)")
    motor: MotorSpec
    power_cap: PositiveFloat = Field(description="largest power drawn from the accumulator [W] (FS rules: 80 kW)")
    accumulator: AccumulatorSpec
    regen: Optional[RegenSpec] = Field(None, description="regenerative braking (none if absent)")
    torque_vectoring: Optional[TorqueVectoringSpec] = Field(
        None, description="yaw-rate torque vectoring (layout: per_wheel only; none if absent)")

    @model_validator(mode="after")
    def _tv(self) -> "ElectricSpec":
        if self.torque_vectoring is not None and self.layout != "per_wheel":
            raise ValueError("torque_vectoring needs layout: per_wheel (one motor per wheel)")
        return self


_COMBUSTION_KEYS = ("torque_curve", "rev_limit_rpm", "clutch_rpm", "gear_ratios", "upshift_rpm", "downshift_target_rpm")


class PowertrainSpec(Spec):
    """A combustion engine with a gearbox (``type: combustion``, the default) or an electric drive
    (``type: electric`` with an ``electric:`` block; ``final_drive`` is then the fixed reduction from
    motor to wheel and ``efficiency`` its efficiency)."""

    type: Literal["combustion", "electric"] = "combustion"
    torque_curve: Optional[TorqueCurveSpec] = None
    rev_limit_rpm: Optional[PositiveFloat] = None
    clutch_rpm: Optional[NonNegativeFloat] = Field(
        None, description="idle / slipper-clutch speed: the engine never turns slower than this [rpm]"
    )
    engine_inertia: NonNegativeFloat = Field(0.0, description="crank-side rotating inertia [kg m^2]")
    gear_ratios: Optional[list[PositiveFloat]] = Field(None, min_length=1, max_length=8)
    final_drive: PositiveFloat
    upshift_rpm: Optional[PositiveFloat] = None
    downshift_target_rpm: Optional[PositiveFloat] = None
    shift_time: NonNegativeFloat = Field(0.0, description="torque interruption per shift [s]")
    efficiency: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]
    driven_axle: Literal["rear", "front", "all"] = "rear"
    differential: DifferentialSpec = DifferentialSpec()
    fuel_consumption: NonNegativeFloat = Field(
        0.0, description="fuel burnt per unit of engine work [kg/J] (about 8e-8 for a 600 cc engine)"
    )
    electric: Optional[ElectricSpec] = Field(None, description="the electric drive (type: electric)")

    @field_validator("gear_ratios")
    @classmethod
    def _decreasing(cls, v: list[float] | None) -> list[float] | None:
        for i in range(1, len(v or ())):
            if not v[i] < v[i - 1]:
                raise ValueError(f"gear ratios must decrease from first to top gear; gear {i + 1} = {v[i]} follows {v[i - 1]}")
        return v

    @model_validator(mode="after")
    def _kind(self) -> "PowertrainSpec":
        if self.type == "electric":
            given = [k for k in _COMBUSTION_KEYS if getattr(self, k) is not None]
            given += [k for k in ("engine_inertia", "shift_time", "fuel_consumption") if getattr(self, k) != 0.0]
            if given:
                raise ValueError(f"{given[0]} is for a combustion powertrain; an electric one (type: electric) "
                                 "has its motors under electric:")
            if self.electric is None:
                raise ValueError("missing key 'electric': an electric powertrain (type: electric) needs its motors, "
                                 "accumulator and power cap")
            return self
        if self.electric is not None:
            raise ValueError("electric: is for type: electric (this powertrain is combustion)")
        for k in _COMBUSTION_KEYS:
            if getattr(self, k) is None:
                raise ValueError(f"missing key '{k}' (a combustion powertrain needs it)")
        if self.upshift_rpm > self.rev_limit_rpm:
            raise ValueError(f"upshift_rpm {self.upshift_rpm} is above rev_limit_rpm {self.rev_limit_rpm}")
        if self.downshift_target_rpm >= self.upshift_rpm:
            raise ValueError(
                f"downshift_target_rpm {self.downshift_target_rpm} must be below upshift_rpm {self.upshift_rpm}"
            )
        if self.torque_curve.rpm[-1] < self.rev_limit_rpm * 0.5:
            raise ValueError("the torque curve ends below half the rev limit; extend torque_curve.rpm")
        if self.driven_axle == "all" and self.differential.type in ("clutch_pack", "torque_bias"):
            raise ValueError(f"differential.type {self.differential.type} couples the two wheels of one axle: "
                             "use driven_axle rear or front")
        return self


class BrakeSpec(Spec):
    max_torque: PositiveFloat = Field(description="total brake torque at full pedal, all four wheels [N m]")
    bias_front: Fraction = Field(description="front share of the brake torque")


class AeroSpec(Spec):
    drag_coefficient: NonNegativeFloat
    frontal_area: NonNegativeFloat
    air_density: PositiveFloat = 1.225
    downforce_front: Optional[NonNegativeFloat] = Field(None, description="front-axle downforce per (m/s)^2 [N s^2/m^2]")
    downforce_rear: Optional[NonNegativeFloat] = Field(None, description="rear-axle downforce per (m/s)^2 [N s^2/m^2]")
    cl_area: Optional[NonNegativeFloat] = Field(None, description="lift coefficient x area, positive = downforce [m^2]")
    centre_of_pressure: Optional[Fraction] = Field(None, description="front-axle share of the downforce")

    @model_validator(mode="after")
    def _one_form(self) -> "AeroSpec":
        per_axle = self.downforce_front is not None or self.downforce_rear is not None
        cla = self.cl_area is not None or self.centre_of_pressure is not None
        if per_axle and cla:
            raise ValueError("give either downforce_front/downforce_rear or cl_area/centre_of_pressure, not both")
        if per_axle and (self.downforce_front is None or self.downforce_rear is None):
            raise ValueError("downforce_front and downforce_rear go together")
        if cla and (self.cl_area is None or self.centre_of_pressure is None):
            raise ValueError("cl_area and centre_of_pressure go together")
        return self


class SlipLimiterSpec(Spec):
    model: Literal["exponential", "linear", "off"] = "exponential"
    slip: Literal["combined", "longitudinal"] = Field(
        "combined", description="what it watches: the wheel's combined slip (the thesis's) or its longitudinal "
        "slip alone (a wheel-speed based system), as an equivalent angle atan(slip) in degrees")
    max_slip_deg: PositiveFloat = 8.0
    aggression: NonNegativeFloat = Field(
        description="exponential: exponent x 50; linear: percent of pedal released per degree of over-slip"
    )


class DriverSpec(Spec):
    traction_control: SlipLimiterSpec
    anti_lock: SlipLimiterSpec
    counter_steer_gain: NonNegativeFloat = Field(0.7, description="steer against the drift rate [s]")
    max_steer_deg: PositiveFloat = 40.0
    max_steer_rate_deg_s: PositiveFloat = 360.0
    preview_time: _above(0.0, 10.0) = Field(0.5, description="pure-pursuit look-ahead time [s]")
    min_preview: _above(0.0, 100.0) = Field(3.0, description="shortest look-ahead distance [m]")
    speed_response_time: Annotated[float, Field(ge=0.01, le=10.0, allow_inf_nan=False)] = Field(
        0.25, description="a speed error is corrected with the acceleration error / this, on top of the "
        "target's own acceleration [s]")
    pedal_preview: Annotated[float, Field(ge=0.0, le=2.0, allow_inf_nan=False)] = Field(
        0.02, description="the speed plan is read this far ahead of the car, for the pedals' and tyres' lag [s]")
    wide_line_lift: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)] = Field(
        0.5, description="the target speed drops by this per metre the car runs wide of the line [m/s per m]")
    grip_margin: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = Field(
        0.95, description="the driver's speed plan uses this share of the tyres' grip")
    reaction_time: PositiveFloat = Field(0.1, description="first-order lag of the drift rate the driver reacts to [s]")
    drift_reference: Literal["course", "run_average"] = Field(
        "course", description="the drift angle the driver counter-steers against is yaw minus the car's own "
        "course (default), or minus the course averaged over the whole run, as the thesis's code computes it")


class VehicleSpec(Spec):
    name: Name
    source: Text = Field("", description="where the numbers come from")
    mass: MassSpec
    cg: CGSpec
    geometry: GeometrySpec
    inertia: InertiaSpec
    suspension: SuspensionSpec
    tyre: TyreSpec
    powertrain: PowertrainSpec
    brakes: BrakeSpec
    aero: AeroSpec
    driver: DriverSpec

    _cg_inside = model_validator(mode="after")(cross_checks(
        (lambda v: np.logical_not(v.cg.x < v.geometry.wheelbase),
         lambda v: f"cg.x = {v.cg.x} m puts the CG outside the wheelbase (0 < cg.x < {v.geometry.wheelbase} m)"),
        (lambda v: np.abs(v.cg.y) >= 0.5 * np.minimum(v.geometry.track_front, v.geometry.track_rear),
         lambda v: f"cg.y = {v.cg.y} m is outside the track "
                   f"(|cg.y| < {0.5 * min(v.geometry.track_front, v.geometry.track_rear)} m)"),
        (lambda v: np.logical_and(v.suspension.anti_squat > 0, v.powertrain.driven_axle == "front"),
         lambda v: "suspension.anti_squat needs driven rear wheels (driven_axle is front)"),
        *((lambda v, axle=axle: getattr(v.suspension, axle).roll_centre_height >= v.cg.z,
           lambda v, axle=axle: f"suspension.{axle}.roll_centre_height = "
                                f"{getattr(v.suspension, axle).roll_centre_height} m is not below the CG "
                                f"(cg.z = {v.cg.z} m)") for axle in ("front", "rear")),
    ))


# --------------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------------
RoadHeight = _range(-1.0, 1.0)
StepLength = _range(1e-3, MAX_DISTANCE)
Wavelength = _range(0.01, 1e5)
Frequency = _above(0.0, 1000.0)


class RoadSpec(Spec):
    profile: Literal["flat", "step", "sine", "iso8608"] = "flat"
    input: Literal["space", "time"] = Field(
        "space", description="space: height by distance along the path; time: a post rig under a standing car"
    )
    sides: Literal["both", "left", "right"] = "both"
    height: RoadHeight = Field(0.0, description="step height or sine amplitude [m]")
    at: Distance = Field(0.0, description="step position [m] (space) or time [s] (time)")
    step_length: Optional[StepLength] = Field(
        None, description="the step rises over this length [m] or time [s] (default 0.05 m / 0.01 s)"
    )
    wavelength: Wavelength = Field(1.0, description="sine wavelength [m] (space input)")
    frequency: Frequency = Field(1.0, description="sine frequency [Hz] (time input)")
    roughness_class: Literal["A", "B", "C", "D", "E", "F", "G", "H"] = "A"
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seed of the ISO 8608 phases (the kernel's i32)")

    @model_validator(mode="after")
    def _check(self) -> "RoadSpec":
        if self.profile == "iso8608" and self.input != "space":
            raise ValueError("iso8608 roughness is a profile in space: use input: space")
        return self


ExitKind = Literal["distance", "x_above", "y_above", "y_below", "speed_below", "time", "path", "laps"]


_EXIT_RANGE = {  # kind -> (lowest, highest value, unit)
    "distance": (0.0, MAX_DISTANCE, "m"), "x_above": (-MAX_DISTANCE, MAX_DISTANCE, "m"),
    "y_above": (-MAX_DISTANCE, MAX_DISTANCE, "m"), "y_below": (-MAX_DISTANCE, MAX_DISTANCE, "m"),
    "speed_below": (0.0, MAX_SPEED, "m/s"), "time": (0.0, MAX_TIME, "s"), "path": (0.0, MAX_DISTANCE, "m"),
    "laps": (0.0, MAX_LAPS, "laps"),
}


class ExitSpec(Spec):
    kind: ExitKind
    value: FiniteFloat

    @model_validator(mode="after")
    def _in_range(self) -> "ExitSpec":
        lo, hi, unit = _EXIT_RANGE[self.kind]
        if not lo <= self.value <= hi or (self.kind == "laps" and self.value == 0):
            low = "0 <" if self.kind == "laps" else f"{lo:g} <="
            raise ValueError(f"a {self.kind} exit needs {low} value <= {hi:g} {unit}, got {self.value:.6g}")
        return self


Acceleration = _range(-100.0, 100.0)


class SectorSpec(Spec):
    """One piece of a manoeuvre: what the driver aims for, and when it is over."""

    steer: Literal["line", "fixed", "path"] = Field(
        description="line: pure pursuit of the line y = y_target; fixed: a fixed road-wheel angle; "
        "path: pure-pursuit on the scene's path"
    )
    y_target: Position = 0.0
    steer_deg: Angle90 = 0.0
    yaw_limit_deg: Optional[Angle180] = Field(
        None, description="fixed steer: once |yaw| passes this, hold yaw at it instead"
    )
    counter_steer: bool = True
    throttle: Fraction = 0.0
    brake: Fraction = 0.0
    speed: Optional[Speed] = Field(None, description="hold this speed [m/s] instead of open pedals")
    speed_ramp: Acceleration = Field(0.0, description="change of the held speed per second [m/s^2]")
    follow_speed_plan: bool = Field(False, description="take the target speed from the path's speed plan")
    exit: ExitSpec

    @model_validator(mode="after")
    def _check(self) -> "SectorSpec":
        if self.follow_speed_plan and self.steer != "path":
            raise ValueError("follow_speed_plan needs steer: path")
        return self


CircleRadius = _range(1.0, 10_000.0)


class CircleSpec(Spec):
    radius: CircleRadius = Field(description="[m]")
    direction: Literal["left", "right"] = "left"


class ManoeuvreSpec(Spec):
    initial_speed: Speed = Field(0.0, description="speed at t = 0 [m/s], at most limits.max_speed")
    sectors: list[SectorSpec] = Field(min_length=1, max_length=32)
    circle: Optional[CircleSpec] = Field(None, description="the path for steer: path (a constant radius)")
    hold_still: bool = Field(False, description="post-rig test: the car is held in place (no planar motion)")
    electric_power_limit: Optional[_above(0.0, 1.0e6)] = Field(
        None, description="the driver's power map for this event: an electric car draws at most this from its "
        "accumulator (its own power_cap where lower) [W]; a combustion car is not affected")


MaxSpeed = _above(0.0, MAX_SPEED)
YawRate = _above(0.0, 100.0)


class LimitsSpec(Spec):
    max_time: Duration = Field(description="timeout: a vehicle still running then is flagged [s]")
    spin_drift_deg: Angle180 = 60.0
    max_speed: MaxSpeed = Field(MAX_SPEED, description="a vehicle faster than this has run away [m/s]")
    max_yaw_rate: YawRate = 10.0
    lift_off_time: Duration = Field(2.0, description="a wheel off the ground this long is a divergence [s]")


TimeStep = _range(MIN_DT, MAX_DT)
TraceRate = _range(0.01, 1e5)


class SceneSpec(Spec):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False,
                              arbitrary_types_allowed=True)

    name: Name
    description: Text = ""
    vehicle: FileName = Field(description="vehicle YAML file, relative to this scene's folder")
    dt: TimeStep = Field(0.001, description="time step [s]")
    road: RoadSpec = RoadSpec()
    manoeuvre: ManoeuvreSpec
    limits: LimitsSpec
    track: Optional[TrackSpec] = Field(
        None, description="the circuit: a track file (scenes/tracks/*.yaml) or an inline track section"
    )
    trace_hz: TraceRate = Field(100.0, description="trace samples per second (at most one per step)")
    response: Optional[Literal["step_steer"]] = Field(
        None, description="extra metrics from the recorded response (step_steer: ISO 7401 yaw-rate response)"
    )
    metrics: list[str] = Field(
        default_factory=lambda: list(DEFAULT_METRICS), max_length=200, description="metrics shown in tables and reports"
    )

    @model_validator(mode="after")
    def _path_needed(self) -> "SceneSpec":
        has_path = self.manoeuvre.circle is not None or self.track is not None
        if self.manoeuvre.circle is not None and self.track is not None:
            raise ValueError("give either manoeuvre.circle or track, not both")
        for i, sec in enumerate(self.manoeuvre.sectors):
            if (sec.steer == "path" or sec.exit.kind in ("path", "laps")) and not has_path:
                raise ValueError(f"manoeuvre.sectors[{i}] follows a path: the scene needs a track or manoeuvre.circle")
            if sec.follow_speed_plan and self.track is None:
                raise ValueError(f"manoeuvre.sectors[{i}].follow_speed_plan needs a track")
            if sec.exit.kind == "laps" and self.track is not None and self.track.closed:
                lines = math.ceil(sec.exit.value) * (len(self.track.sectors or ()) + 1)
                if lines > MAX_TIMING_LINES:
                    raise ValueError(
                        f"manoeuvre.sectors[{i}].exit: {sec.exit.value:g} laps of {len(self.track.sectors or ()) + 1} "
                        f"sectors cross {lines} timing lines, more than the {MAX_TIMING_LINES} a run records")
        return self

    @field_validator("metrics")
    @classmethod
    def _known_metrics(cls, v: list[str]) -> list[str]:
        import difflib

        from .inputs import shown_key

        for name in v:
            if name not in ALL_METRICS:
                close = difflib.get_close_matches(name, ALL_METRICS, n=1) if len(name) <= 64 else []
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise ValueError(f"unknown metric '{shown_key(name)}'{hint}")
        return v

    @field_validator("limits")
    @classmethod
    def _step_budget(cls, v: LimitsSpec, info: ValidationInfo) -> LimitsSpec:
        dt, man = info.data.get("dt"), info.data.get("manoeuvre")
        if dt is not None and v.max_time / dt > MAX_STEPS:
            raise ValueError(f"max_time = {v.max_time:g} s at dt = {dt:g} s is {v.max_time / dt:.3g} steps, more "
                             f"than the {MAX_STEPS:.0e} a run may take (max_time <= {MAX_STEPS * dt:g} s at this dt)")
        if man is not None and man.initial_speed > v.max_speed:
            raise ValueError(f"max_speed = {v.max_speed:g} m/s is below manoeuvre.initial_speed = "
                             f"{man.initial_speed:g} m/s: the run would stop as a runaway at once")
        return v
