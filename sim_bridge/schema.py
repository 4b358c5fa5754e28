"""Typed configuration of the robot, actuators, sensors, plant and scenarios.

Each ``*Config.from_fields`` reads one section of a parameter file through
:class:`sim_bridge.config.Fields`, validates every value (names, sizes,
ranges) and returns a frozen dataclass. ``load_*`` read the file itself.
Frames and units are given in the YAML files' comments.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_bridge import clock
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields, load_section

N_JOINTS = 7
JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, N_JOINTS + 1))
LINK_NAMES = tuple(f"link_{i}" for i in range(1, N_JOINTS + 1))
BODY_NAMES = ("base",) + LINK_NAMES


# --------------------------------------------------------------------- shapes
@dataclass(frozen=True)
class Shape:
    """Contact geometry of one body, in that body's frame.

    ``capsule``: segment ``p0``-``p1`` with ``radius``; ``sphere``: ``center``,
    ``radius``; ``box``: ``center``, ``half_extents`` (axis-aligned in the body frame).
    """

    type: str
    radius: float = 0.0
    p0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    p1: np.ndarray = field(default_factory=lambda: np.zeros(3))
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    half_extents: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def from_fields(f: Fields) -> "Shape":
        kind = f.variant("type", ("capsule", "sphere", "box"))
        if kind == "capsule":
            shape = Shape(kind, radius=f.number("radius", gt=0), p0=f.vector("p0", 3),
                          p1=f.vector("p1", 3))
        elif kind == "sphere":
            shape = Shape(kind, radius=f.number("radius", gt=0), center=f.vector("center", 3))
        else:
            shape = Shape(kind, center=f.vector("center", 3),
                          half_extents=f.vector("half_extents", 3, gt=0))
        f.done()
        return shape


# ---------------------------------------------------------------------- robot
@dataclass(frozen=True)
class LinkConfig:
    """One arm link (Table 1) and the joint that moves it."""

    name: str
    length: float           # [m] joint i to joint i+1, along link_i's +z
    mass: float             # [kg]
    inertia: np.ndarray     # [kg m^2] principal, about the CoM, link axes
    com: np.ndarray         # [m] in link_i
    joint_axis: np.ndarray  # unit, in link_i
    shape: Shape


@dataclass(frozen=True)
class RobotConfig:
    base_mass: float
    base_inertia: np.ndarray     # [kg m^2] principal about the base CoM, base axes
    base_shape: Shape
    mount_position: np.ndarray   # [m] joint 1 in base
    links: tuple[LinkConfig, ...]
    ee_offset: np.ndarray        # [m] frame ee in link_7
    base_color: np.ndarray       # RGBA in [0, 1] of the visual geometry (URDF, scene)
    link_color: np.ndarray

    @property
    def shapes(self) -> dict[str, Shape]:
        """Contact shape of every body, keyed by frame name (``base``, ``link_i``)."""
        return {"base": self.base_shape, **{lk.name: lk.shape for lk in self.links}}

    @staticmethod
    def from_fields(f: Fields) -> "RobotConfig":
        base = f.sub("base")
        base_mass = base.number("mass", gt=0)
        base_inertia = base.vector("inertia", 3, gt=0)
        base_shape = Shape.from_fields(base.sub("shape"))
        base.done()
        arm = f.sub("arm")
        mount = arm.vector("mount_position", 3)
        entries = arm.subs("links")
        if arm.has("links") and tuple(entries) != LINK_NAMES:
            arm.fail("links", f"must list exactly {', '.join(LINK_NAMES)} in order, "
                              f"got {', '.join(entries) or 'nothing'}")
        links = []
        for name, lf in entries.items():
            length = lf.number("length", ge=0)
            radius = lf.number("radius", gt=0)
            links.append(LinkConfig(
                name=name, length=length, mass=lf.number("mass", gt=0),
                inertia=lf.vector("inertia", 3, gt=0), com=lf.vector("com", 3),
                joint_axis=lf.vector("joint_axis", 3, unit=True),
                shape=(Shape("capsule", radius=radius, p0=np.zeros(3),
                             p1=np.array([0.0, 0.0, length]))
                       if length > 0 else Shape("sphere", radius=radius, center=np.zeros(3)))))
            lf.done()
        ee = arm.vector("ee_offset", 3)
        arm.done()
        visual = f.sub("visual")
        colors = [visual.vector(key, 4, ge=0, le=1) for key in ("base_color", "link_color")]
        visual.done()
        f.done()
        # A zero-length last link carries the tool: its capsule reaches the end-effector frame,
        # so it sticks out of the previous link's end cap (else it could never be touched alone).
        last = links[-1] if links else None
        if last is not None and last.length == 0 and np.linalg.norm(ee) > 0:
            links[-1] = dataclasses.replace(last, shape=Shape(
                "capsule", radius=last.shape.radius, p0=np.zeros(3), p1=ee.copy()))
        return RobotConfig(base_mass, base_inertia, base_shape, mount, tuple(links), ee, *colors)


# ------------------------------------------------------------------ actuators
@dataclass(frozen=True)
class ThrusterConfig:
    f_max: float          # [N]
    pwm_period: float     # [s]
    valve_delay: float    # [s]
    tau_rise: float       # [s]
    tau_fall: float       # [s]
    min_on_time: float    # [s] dead-zone
    names: tuple[str, ...]
    positions: np.ndarray   # (12, 3) [m] in base
    directions: np.ndarray  # (12, 3) unit force directions in base

    @staticmethod
    def from_fields(f: Fields) -> "ThrusterConfig":
        period = f.number("pwm_period", gt=0)
        units = f.subs("units")
        if f.has("units") and not units:
            f.fail("units", "must declare at least one thruster")
        pos, dirs = [], []
        for uf in units.values():
            pos.append(uf.vector("position", 3))
            dirs.append(uf.vector("direction", 3, unit=True))
            uf.done()
        cfg = ThrusterConfig(
            f_max=f.number("f_max", gt=0), pwm_period=period,
            valve_delay=f.number("valve_delay", ge=0, lt=period),
            tau_rise=f.number("tau_rise", gt=0), tau_fall=f.number("tau_fall", gt=0),
            min_on_time=f.number("min_on_time", ge=0, lt=period),
            names=tuple(units), positions=np.array(pos), directions=np.array(dirs))
        f.done()
        return cfg


@dataclass(frozen=True)
class VscmgConfig:
    """4 VSCMGs in a pyramid (Eq. 64-71); unit i's frame {s, t, g} in base at zero gimbal angle."""

    count: int
    skew_angle: float            # [rad] angle between gimbal axis and base +z
    mount_radius: float          # [m]
    I_w: np.ndarray              # [kg m^2] wheel only: (I_ws, I_wt, I_wg)
    I_c: np.ndarray              # [kg m^2] gimbal + wheel: (I_cs, I_ct, I_cg)
    nominal_wheel_speed: float   # [rad/s]
    gimbal_servo_time_constant: float  # [s]
    max_gimbal_rate: float       # [rad/s]
    max_wheel_acceleration: float  # [rad/s^2]

    @property
    def names(self) -> tuple[str, ...]:
        """Command names (``vscmg_i``)."""
        return tuple(f"vscmg_{i}" for i in range(1, self.count + 1))

    @property
    def encoder_names(self) -> tuple[str, ...]:
        """State names on /truth/vscmg and /sensors/vscmg: ``gimbal_i`` then ``wheel_i``."""
        n = range(1, self.count + 1)
        return tuple(f"gimbal_{i}" for i in n) + tuple(f"wheel_{i}" for i in n)

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit vectors (U_s, U_t, U_g) as (count, 3) rows in base, at zero gimbal angle.

        Unit i sits at azimuth 2 pi i / count; g_i is tilted by the skew angle
        from +z toward that azimuth; s_i is horizontal and tangential; t = g x s
        so that {s, t, g} is right-handed (g = s x t).
        """
        az = 2.0 * np.pi * np.arange(self.count) / self.count
        b = self.skew_angle
        U_g = np.stack([np.sin(b) * np.cos(az), np.sin(b) * np.sin(az),
                        np.full_like(az, np.cos(b))], axis=1)
        U_s = np.stack([-np.sin(az), np.cos(az), np.zeros_like(az)], axis=1)
        U_t = np.cross(U_g, U_s)
        return U_s, U_t, U_g

    def positions(self) -> np.ndarray:
        az = 2.0 * np.pi * np.arange(self.count) / self.count
        r = self.mount_radius
        return np.stack([r * np.cos(az), r * np.sin(az), np.zeros_like(az)], axis=1)

    @staticmethod
    def from_fields(f: Fields) -> "VscmgConfig":
        I_w = f.vector("wheel_inertia", 3, gt=0)
        I_c = f.vector("gimbal_wheel_inertia", 3, gt=0)
        if np.any(I_c <= I_w):
            f.fail("gimbal_wheel_inertia", "each gimbal+wheel inertia must exceed the "
                   f"wheel's own (wheel_inertia {list(I_w)}), got {list(I_c)}")
        if abs(I_w[1] - I_w[2]) > 1e-12:
            f.fail("wheel_inertia", "the wheel must be axisymmetric (I_wt = I_wg) for "
                   f"Eq. 64-66 to hold, got {list(I_w)}")
        cfg = VscmgConfig(
            count=f.integer("count", ge=3),
            skew_angle=np.deg2rad(f.number("skew_angle_deg", gt=0, lt=90)),
            mount_radius=f.number("mount_radius", ge=0), I_w=I_w, I_c=I_c,
            nominal_wheel_speed=f.number("nominal_wheel_speed"),
            gimbal_servo_time_constant=f.number("gimbal_servo_time_constant", gt=0),
            max_gimbal_rate=f.number("max_gimbal_rate", gt=0),
            max_wheel_acceleration=f.number("max_wheel_acceleration", gt=0))
        f.done()
        return cfg


@dataclass(frozen=True)
class ActuatorsConfig:
    thrusters: ThrusterConfig
    vscmg: VscmgConfig

    @staticmethod
    def from_fields(f: Fields) -> "ActuatorsConfig":
        cfg = ActuatorsConfig(ThrusterConfig.from_fields(f.sub("thrusters")),
                              VscmgConfig.from_fields(f.sub("vscmg")))
        f.done()
        return cfg


# ---------------------------------------------------------------------- plant
@dataclass(frozen=True)
class GraspGains:
    """The grasp's spring-damper (``plant.grasp``)."""

    stiffness: float           # [N/m] k
    damping: float             # [N s/m] d
    angular_stiffness: float   # [N m/rad] k_r
    angular_damping: float     # [N m s/rad] d_r
    closing_time: float        # [s] the engagement's ramp on closing and on opening

    @staticmethod
    def from_fields(f: Fields) -> "GraspGains":
        gains = GraspGains(stiffness=f.number("stiffness", gt=0), damping=f.number("damping", ge=0),
                           angular_stiffness=f.number("angular_stiffness", gt=0),
                           angular_damping=f.number("angular_damping", ge=0),
                           closing_time=f.number("closing_time", gt=0))
        f.done()
        return gains


@dataclass(frozen=True)
class Grasp:
    """A scenario's grasp (``scenario.grasp``): the target and when the gripper closes, opens."""

    mass: float                # [kg]
    inertia: np.ndarray        # (3,) [kg m^2] principal, about the CoM, target axes
    com: np.ndarray            # (3,) [m] target CoM in ee at t = 0
    close: float               # [s]
    open: float | None         # [s] None: held to the end


    @staticmethod
    def from_fields(f: Fields, duration: float) -> "Grasp":
        target = f.sub("target")
        mass, inertia = target.number("mass", gt=0), target.vector("inertia", 3, gt=0)
        com = target.vector("com", 3)
        target.done()
        close = f.number("close", ge=0)
        if close >= duration:
            f.fail("close", f"must be < the scenario duration ({duration:g} s), got {close:g}")
        opened = f.number("open", gt=0) if f.has("open") else None
        if opened is not None and opened <= close:
            f.fail("open", f"must be > grasp.close ({close:g} s), got {opened:g}")
        f.done()
        return Grasp(mass, inertia, com, close, opened)


@dataclass(frozen=True)
class PlantConfig:
    control_rate: float       # [Hz]
    integration_rate: float   # [Hz]
    mode: str                 # lockstep | realtime
    realtime_factor: float
    lockstep_timeout: float   # [s wall]
    startup_timeout: float    # [s wall]
    stall_limit: int          # lockstep: ticks in a row stepped after a time-out end the run
    exit_at_end: bool
    wait_for_recorder: bool   # do not start ticking before a recorder subscribes
    grasp: GraspGains         # the grasp's spring-damper (sim_bridge/grasp.py)

    @property
    def substeps(self) -> int:
        return round(self.integration_rate / self.control_rate)

    @property
    def tick_ns(self) -> int:
        """[ns] one tick (:func:`sim_bridge.clock.tick_ns`)."""
        return clock.tick_ns(self.control_rate)

    @property
    def dt(self) -> float:
        """[s] one tick (:func:`sim_bridge.clock.tick_s`)."""
        return clock.tick_s(self.control_rate)

    @staticmethod
    def from_fields(f: Fields) -> "PlantConfig":
        cfg = PlantConfig(
            control_rate=f.number("control_rate", gt=0),
            integration_rate=f.number("integration_rate", gt=0),
            mode=f.text("mode", choices=("lockstep", "realtime")),
            realtime_factor=f.number("realtime_factor", gt=0),
            lockstep_timeout=f.number("lockstep_timeout", gt=0),
            startup_timeout=f.number("startup_timeout", gt=0),
            stall_limit=f.integer("stall_limit", ge=1),
            exit_at_end=f.flag("exit_at_end"),
            wait_for_recorder=f.flag("wait_for_recorder", default=False),
            grasp=GraspGains.from_fields(f.sub("grasp")))
        ratio = cfg.integration_rate / cfg.control_rate
        if ratio < 1 or abs(ratio - np.round(ratio)) > 1e-9:
            f.fail("integration_rate", "must be a whole multiple of control_rate "
                   f"({cfg.control_rate:g} Hz), got {cfg.integration_rate:g}")
        tick = clock.NS_PER_S / cfg.control_rate
        if abs(tick - np.round(tick)) > 1e-6:
            f.fail("control_rate", "the tick 1/control_rate must be a whole number of "
                   f"nanoseconds, got {cfg.control_rate:g} Hz")
        f.done()
        return cfg


# -------------------------------------------------------------------- sensors
@dataclass(frozen=True)
class SensorsConfig:
    """Table 3 noise model (values converted to SI in ``config/sensors.yaml``)."""

    seed_offset: int
    rate: float
    gyro: dict            # sigma_noise [rad/s^(1/2)], sigma_bias [rad/s^(3/2)], bias_initial (3,)
    accelerometer: dict   # sigma_noise [m/s^(3/2)], sigma_bias [m/s^(5/2)], bias_initial (3,)
    star_tracker: dict[str, float]
    camera: dict[str, float]
    encoders: dict[str, float]
    joint_velocity: dict[str, float]
    joint_torque: dict[str, float]
    tachometers: dict[str, float]
    wrist_ft: dict        # the wrist F/T sensor (ours): white sigma per sample, bias walk, bias_0

    @staticmethod
    def from_fields(f: Fields) -> "SensorsConfig":
        def group(name: str, keys: tuple[str, ...], positive: tuple[str, ...] = ()) -> dict:
            g = f.sub(name)
            out = {k: g.number(k, gt=0 if k in positive else None, ge=None if k in positive else 0)
                   for k in keys}
            g.done()
            return out

        def imu(name: str) -> dict:
            g = f.sub(name)
            out = {"sigma_noise": g.number("sigma_noise", ge=0),
                   "sigma_bias": g.number("sigma_bias", ge=0),
                   "bias_initial": g.vector("bias_initial", 3)}
            g.done()
            return out

        def wrist() -> dict:
            g = f.sub("wrist_ft")
            out = {k: g.number(k, ge=0) for k in ("sigma_force", "sigma_torque",
                                                  "sigma_bias_force", "sigma_bias_torque")}
            out.update({k: g.vector(k, 3) for k in ("bias_initial_force", "bias_initial_torque")})
            g.done()
            return out

        vision = ("rate", "sigma", "correlation_time")
        cfg = SensorsConfig(
            seed_offset=f.integer("seed_offset", ge=0), rate=f.number("rate", gt=0),
            gyro=imu("gyro"), accelerometer=imu("accelerometer"),
            star_tracker=group("star_tracker", vision, positive=("rate", "correlation_time")),
            camera=group("camera", vision, positive=("rate", "correlation_time")),
            encoders=group("encoders", ("sigma",)),
            joint_velocity=group("joint_velocity", ("sigma",)),
            joint_torque=group("joint_torque", ("sigma",)),
            tachometers=group("tachometers", ("sigma_gimbal_angle", "sigma_gimbal_rate",
                                              "sigma_wheel_angle", "sigma_wheel_speed")),
            wrist_ft=wrist())
        f.done()
        return cfg


# ------------------------------------------------------------------ scenarios
@dataclass(frozen=True)
class Obstacle:
    """A fixed obstacle in world: ``plane`` (solid on the side opposite ``normal``) or ``sphere``.

    The contact normal force is k*delta + d*delta_dot, never pulling (Sect. VI.A).
    """

    name: str
    type: str
    stiffness: float   # [N/m]
    damping: float     # [N s/m]
    point: np.ndarray = field(default_factory=lambda: np.zeros(3))   # plane: a point on it
    normal: np.ndarray = field(default_factory=lambda: np.zeros(3))  # plane: unit, out of the solid
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))  # sphere
    radius: float = 0.0                                              # sphere


@dataclass(frozen=True)
class ScriptedForce:
    """A force applied at a fixed point of a body during [start, start + duration)."""

    name: str
    body: str            # base or link_i
    point: np.ndarray    # [m] in the body's frame
    force: np.ndarray    # [N] in world
    start: float         # [s]
    duration: float      # [s]


@dataclass(frozen=True)
class InitialState:
    base_position: np.ndarray          # [m] base CoM in world
    base_orientation: np.ndarray       # unit quaternion R_tb, (x, y, z, w)
    base_linear_velocity: np.ndarray   # [m/s] v_b in base
    base_angular_velocity: np.ndarray  # [rad/s] omega_b in base
    joint_positions: np.ndarray        # [rad]
    joint_velocities: np.ndarray       # [rad/s]
    gimbal_angles: np.ndarray          # [rad]
    wheel_speeds: np.ndarray | None    # [rad/s]; None = nominal


@dataclass(frozen=True)
class Manoeuvre:
    """The nominal end-effector motion: a trapezoidal velocity profile along a world axis."""

    axis: np.ndarray        # unit, world
    distance: float         # [m]
    peak_speed: float       # [m/s]
    acceleration: float     # [m/s^2]
    start: float            # [s]


#: The reactions while the end effector holds a target (flight/controller.py).
GRASP_REACTIONS = ("release", "hold_ee")


@dataclass(frozen=True)
class ControllerScenario:
    """What the controller does in this scenario (Sect. VI.C)."""

    initial_mode: str                 # NOMINAL (run the manoeuvre) or HOLD (keep the initial pose)
    reaction_enabled: bool            # False: keep pushing (the paper's comparison run)
    manoeuvre: Manoeuvre | None
    grasp_reaction: str = "release"   # holding a target: release, or hold_ee (Sect. VII)
    holds_target: bool = False        # the scenario has a grasp (ScenarioConfig sets it)

    @staticmethod
    def from_fields(f: Fields) -> "ControllerScenario":
        man = None
        if f.has("manoeuvre"):
            m = f.sub("manoeuvre")
            man = Manoeuvre(axis=m.vector("axis", 3, unit=True), distance=m.number("distance", gt=0),
                            peak_speed=m.number("peak_speed", gt=0),
                            acceleration=m.number("acceleration", gt=0), start=m.number("start", ge=0))
            m.done()
        cfg = ControllerScenario(initial_mode=f.text("initial_mode", choices=("NOMINAL", "HOLD")),
                                 reaction_enabled=f.flag("reaction_enabled"), manoeuvre=man,
                                 grasp_reaction=f.text("grasp_reaction", default="release",
                                                       choices=GRASP_REACTIONS))
        f.done()
        return cfg


HOLD_POSE = ControllerScenario("HOLD", reaction_enabled=False, manoeuvre=None)


# --------------------------------------------------------------------- faults
#: Fault types a scenario can inject (ours, beyond the paper; sim_bridge/faults.py applies
#: the sensor and actuator ones, nodes/health.py the node crash).
FAULT_TYPES = ("sensor_dropout", "encoder_stuck", "encoder_bias", "thruster_failed_off",
               "thruster_failed_on", "gimbal_lock", "node_crash")
#: What ``sensor_dropout`` can take out: the sensors node's messages.
DROPOUT_SENSORS = ("imu", "star_tracker", "camera", "joint_states", "vscmg", "wrist_wrench")
#: Nodes that ``node_crash`` can kill (the graph of tools/graph.py; a test keeps them equal).
GRAPH_NODES = ("plant", "sensors", "attitude_ekf", "velocity_kf", "observer", "controller",
               "allocator", "scene")
_FAULT_TARGET = {"sensor_dropout": "sensor", "encoder_stuck": "joint", "encoder_bias": "joint",
                 "thruster_failed_off": "thruster", "thruster_failed_on": "thruster",
                 "gimbal_lock": "vscmg", "node_crash": "node"}


@dataclass(frozen=True)
class Fault:
    """One injected fault, active over simulation time [start, start + duration).

    ``duration`` None: until the end of the run (a node crash has none). The
    target field of its type is set: ``sensor`` (sensor_dropout), ``joint``
    (encoder_*), ``thruster`` (thruster_failed_*), ``vscmg`` (gimbal_lock, 1-based
    as the command names ``vscmg_i``) or ``node`` (node_crash); ``bias`` [rad] for
    encoder_bias. ``where`` names the file and field for checks made later
    (:func:`check_fault_targets`).
    """

    name: str
    type: str
    start: float                  # [s] simulation time
    duration: float | None = None  # [s]
    sensor: str = ""
    joint: str = ""
    thruster: str = ""
    vscmg: int = 0
    node: str = ""
    bias: float = 0.0             # [rad]
    where: str = ""

    @property
    def target(self) -> str:
        """The faulty unit, as written in the scenario (``imu``, ``joint_3``, ``thruster_2``,
        ``vscmg_1``, ``controller``)."""
        value = getattr(self, _FAULT_TARGET[self.type])
        return f"vscmg_{value}" if self.type == "gimbal_lock" else str(value)

    @property
    def start_ns(self) -> int:
        return round(self.start * 1e9)

    @property
    def end_ns(self) -> int | None:
        return None if self.duration is None else round((self.start + self.duration) * 1e9)

    def active(self, ns: int) -> bool:
        """True at the tick stamped ``ns`` [ns] inside [start, start + duration)."""
        return ns >= self.start_ns and (self.duration is None or ns < self.end_ns)

    def describe(self) -> str:
        span = (f"from t={self.start:g} s" if self.duration is None
                else f"t={self.start:g}-{self.start + self.duration:g} s")
        extra = f" by {self.bias:g} rad" if self.type == "encoder_bias" else ""
        return f"{self.name}: {self.type} {self.target}{extra}, {span}"

    @staticmethod
    def from_fields(name: str, f: Fields, duration_of_run: float) -> "Fault":
        kind = f.variant("type", FAULT_TYPES)
        start = f.number("start", ge=0)
        if start >= duration_of_run:
            f.fail("start", f"must be < the scenario duration ({duration_of_run:g} s), "
                            f"got {start:g}")
        args: dict = {}
        if kind == "node_crash":
            args["node"] = f.text("node", choices=GRAPH_NODES)
        else:
            if f.has("duration"):
                args["duration"] = f.number("duration", gt=0)
            target = _FAULT_TARGET[kind]
            if target == "sensor":
                args["sensor"] = f.text("sensor", choices=DROPOUT_SENSORS)
            elif target == "joint":
                args["joint"] = f.text("joint", choices=JOINT_NAMES)
                if kind == "encoder_bias":
                    args["bias"] = f.number("bias")
                    if args["bias"] == 0.0:
                        f.fail("bias", "must be non-zero (a zero bias is no fault)")
            elif target == "thruster":
                args["thruster"] = f.text("thruster")
            else:
                args["vscmg"] = f.integer("vscmg", ge=1)
        fault = Fault(name=name, type=kind, start=start, where=f"{f.source}: {f.path}", **args)
        f.done()
        return fault


def check_fault_targets(scenario: "ScenarioConfig", actuators: ActuatorsConfig) -> None:
    """The thrusters and VSCMGs a scenario's faults name exist (ConfigError naming each bad
    field)."""
    problems = []
    names = actuators.thrusters.names
    for fault in scenario.faults:
        if fault.thruster and fault.thruster not in names:
            problems.append(f"{fault.where}.thruster: no thruster '{fault.thruster}' in the "
                            f"actuators (names {names[0]} .. {names[-1]})")
        if fault.vscmg and fault.vscmg > actuators.vscmg.count:
            problems.append(f"{fault.where}.vscmg: must be 1 .. {actuators.vscmg.count} "
                            f"(the VSCMG count), got {fault.vscmg}")
    if problems:
        raise ConfigError(*problems)


@dataclass(frozen=True)
class ScenarioConfig:
    name: str
    description: str
    duration: float        # [s] simulated
    seed: int
    open_loop: bool        # plant expects no actuator commands
    initial: InitialState
    obstacles: tuple[Obstacle, ...]
    forces: tuple[ScriptedForce, ...]
    controller: ControllerScenario = HOLD_POSE
    faults: tuple[Fault, ...] = ()
    grasp: Grasp | None = None     # a target the end effector holds (sim_bridge/grasp.py)

    @staticmethod
    def from_fields(f: Fields) -> "ScenarioConfig":
        ini = f.sub("initial_state")
        quat = ini.vector("base_orientation", 4, default=[0.0, 0.0, 0.0, 1.0])
        if abs(np.linalg.norm(quat) - 1.0) > 1e-6:
            ini.fail("base_orientation", f"must be a unit quaternion (x, y, z, w), "
                                         f"norm {np.linalg.norm(quat):.6f}")
        initial = InitialState(
            base_position=ini.vector("base_position", 3, default=[0.0, 0.0, 0.0]),
            base_orientation=quat,
            base_linear_velocity=ini.vector("base_linear_velocity", 3, default=[0.0] * 3),
            base_angular_velocity=ini.vector("base_angular_velocity", 3, default=[0.0] * 3),
            joint_positions=ini.vector("joint_positions", N_JOINTS),
            joint_velocities=ini.vector("joint_velocities", N_JOINTS, default=[0.0] * N_JOINTS),
            gimbal_angles=ini.vector("gimbal_angles", 4, default=[0.0] * 4),
            wheel_speeds=(ini.vector("wheel_speeds", 4) if ini.has("wheel_speeds") else None))
        ini.done()

        obstacles = []
        if f.has("obstacles"):
            for name, of in f.subs("obstacles").items():
                kind = of.variant("type", ("plane", "sphere"))
                common = dict(name=name, type=kind, stiffness=of.number("stiffness", gt=0),
                              damping=of.number("damping", ge=0))
                if kind == "plane":
                    obstacles.append(Obstacle(**common, point=of.vector("point", 3),
                                              normal=of.vector("normal", 3, unit=True)))
                else:
                    obstacles.append(Obstacle(**common, center=of.vector("center", 3),
                                              radius=of.number("radius", gt=0)))
                of.done()
        forces = []
        if f.has("external_forces"):
            for name, ff in f.subs("external_forces").items():
                forces.append(ScriptedForce(
                    name=name, body=ff.text("link", choices=BODY_NAMES),
                    point=ff.vector("point", 3), force=ff.vector("force", 3),
                    start=ff.number("start", ge=0), duration=ff.number("duration", gt=0)))
                ff.done()
        controller = (ControllerScenario.from_fields(f.sub("controller")) if f.has("controller")
                      else HOLD_POSE)
        duration = f.number("duration", gt=0)
        grasp = Grasp.from_fields(f.sub("grasp"), duration) if f.has("grasp") else None
        controller = dataclasses.replace(controller, holds_target=grasp is not None)
        faults = (tuple(Fault.from_fields(name, ff, duration)
                        for name, ff in f.subs("faults").items()) if f.has("faults") else ())
        cfg = ScenarioConfig(
            name=f.text("name"), description=f.text("description", default=""),
            duration=duration, seed=f.integer("seed", ge=0),
            open_loop=f.flag("open_loop", default=False), initial=initial,
            obstacles=tuple(obstacles), forces=tuple(forces), controller=controller,
            faults=faults, grasp=grasp)
        f.done()
        return cfg


# ----------------------------------------------------------------- file level
def load_robot(path: str | Path = CONFIG_DIR / "robot.yaml") -> RobotConfig:
    return RobotConfig.from_fields(load_section(path, "robot"))


def load_actuators(path: str | Path = CONFIG_DIR / "actuators.yaml") -> ActuatorsConfig:
    return ActuatorsConfig.from_fields(load_section(path, "actuators"))


def load_sensors(path: str | Path = CONFIG_DIR / "sensors.yaml") -> SensorsConfig:
    return SensorsConfig.from_fields(load_section(path, "sensors"))


def load_plant(path: str | Path = CONFIG_DIR / "plant.yaml") -> PlantConfig:
    return PlantConfig.from_fields(load_section(path, "plant"))


def load_scenario(path: str | Path) -> ScenarioConfig:
    return ScenarioConfig.from_fields(load_section(path, "scenario"))

def load_run(scenario: str | Path, config_dir: str | Path = CONFIG_DIR) -> ScenarioConfig:
    """The scenario, checked with the robot, actuators, sensors and plant files of
    ``config_dir`` and the fault targets: one ConfigError with every bad field of every
    file; returns the scenario."""
    config_dir = Path(config_dir)
    loaded, errors = {}, []
    for name, load, path in (("scenario", load_scenario, scenario),
                             ("robot", load_robot, config_dir / "robot.yaml"),
                             ("actuators", load_actuators, config_dir / "actuators.yaml"),
                             ("sensors", load_sensors, config_dir / "sensors.yaml"),
                             ("plant", load_plant, config_dir / "plant.yaml")):
        try:
            loaded[name] = load(path)
        except ConfigError as exc:
            errors.append(exc)
    if not errors:
        try:
            check_fault_targets(loaded["scenario"], loaded["actuators"])
        except ConfigError as exc:
            errors.append(exc)
    if errors:
        raise ConfigError.combine(errors)
    return loaded["scenario"]


__all__ = ["ConfigError", "RobotConfig", "ActuatorsConfig", "SensorsConfig", "PlantConfig",
           "ScenarioConfig", "load_robot", "load_actuators", "load_sensors", "load_plant",
           "load_scenario", "load_run", "JOINT_NAMES", "LINK_NAMES", "BODY_NAMES"]
