"""Each node's own parameters, declared once as data (:mod:`.parameters` says what from).

The loop nodes also declare the shared :class:`~.parameters.LoopSelection` and
:class:`~.parameters.LoopRate` and the scheduling :class:`~.realtime.RealtimeParameters`; the
docs' tables are generated from these classes (:mod:`.parameter_tables`), so a parameter is
named, typed, bounded and described here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import ParameterType

from ..core.plant import default_output_joint
from ..core.sampled import TIMING_MODES
from ..core.sensor import Sensor
from ..runs.bag import DEFAULT_TOPICS, STORAGES
from .parameters import ParameterSpec, RuntimeDefault, parameter

#: Where measurement's effort (the voltage applied over the last period) comes from.
APPLIED_VOLTAGE = ("driver_effort", "forwarded")
COMMAND_TYPES = ("float64_multi_array", "float64")
THETA_UNITS = ("rad", "counts")
ALPHA_UNITS = ("rad", "volts")

#: y's joint on the loop topics: the scenario plant's (``servo`` for the SLFM, else ``y``).
PLANT_OUTPUT_JOINT = RuntimeDefault(
    "`servo` (SLFM), else `y`", lambda context: default_output_joint(context["scenario"].plant.state_names)
)
INPUT_JOINT = "joint name of the voltage command"


@dataclass(frozen=True)
class SimulatorParameters:
    """plant_simulator: run length, lockstep waits, the simulated sensor and plant."""

    plant_perturbation: str = parameter(
        "",
        "simulate this fixed off-nominal plant instead of the scenario's (YAML in the form of a "
        "scenario's uncertainty: with fixed values, e.g. {constants: {Km: 0.0088, Ks: 1.49}}); "
        "the observer and controller keep their design on the scenario's plant",
    )
    duration: float = parameter(0.0, "run length (0 = until stopped)", low=0.0, high=1e7, unit="s")
    command_timeout: float = parameter(
        0.05, "hold 0 V when no command came for this long", low=1e-4, high=60.0, unit="s", read_only=False
    )
    lockstep_timeout: float = parameter(
        1.0,
        "lockstep: warn and re-send a sample after this long",
        low=0.01,
        high=600.0,
        unit="s",
        read_only=False,
    )
    plant_substeps: int = parameter(1, "RK4 steps per sample", low=1, high=1000)
    output_joint: str = parameter(PLANT_OUTPUT_JOINT, "joint name of y")
    input_joint: str = parameter("motor", INPUT_JOINT)
    use_disturbance_topic: bool = parameter(
        True, "take the external disturbance w from the disturbance topic"
    )
    wait_for_peers: bool = parameter(
        True, "lockstep: start only once observer, controller and generator are up"
    )
    required_recorders: int = parameter(
        0, "lockstep: also wait for this many ground_truth subscribers (recorders)", low=0, high=100
    )
    exit_when_finished: bool = parameter(
        False,
        "stop the process once the run of `duration` is complete (what a launch with a duration expects)",
    )
    encoder_counts_per_rev: int = parameter(
        0, "quantize y like an encoder of this many counts (0 = exact)", low=0, high=10**9
    )
    alpha_noise_std: float = parameter(
        0.0, "std of the noise on alpha in joint_states", low=0.0, high=10.0, unit="rad"
    )
    measurement_delay_samples: int = parameter(
        0, "y in the measurement is this many samples old", low=0, high=1000
    )
    noise_seed: int = parameter(0, "seed of the measurement noise", low=0, high=2**31 - 1)
    single_command_source: bool = parameter(
        True,
        "accept command from one publisher only, the first seen (told by its GID); the others' "
        "commands are refused, logged and counted on /diagnostics",
    )

    def sensor(self) -> Sensor:
        """The simulated sensor these parameters describe."""
        return Sensor(
            counts_per_rev=self.encoder_counts_per_rev,
            alpha_noise_std=self.alpha_noise_std,
            delay_samples=self.measurement_delay_samples,
            seed=self.noise_seed,
        )


@dataclass(frozen=True)
class ObserverParameters:
    """observer: the joint it reads and its health limit."""

    output_joint: str = parameter(PLANT_OUTPUT_JOINT, "joint name of y")
    innovation_limit: float = parameter(
        1.0,
        "|y - C x-hat| above this is reported as unhealthy on /diagnostics (0 = off)",
        low=0.0,
        high=1e9,
        read_only=False,
    )


@dataclass(frozen=True)
class ControllerParameters:
    """controller: its joints (the gains are :data:`GAIN_SPECS`, declared as the scenario has them)."""

    output_joint: str = parameter(PLANT_OUTPUT_JOINT, "joint name of y and r")
    input_joint: str = parameter("motor", INPUT_JOINT)


def _scenario_gain(name: str, fallback: Any = None) -> RuntimeDefault:
    """The gain ``name`` of the controller's scenario entry (``c1``, ``c`` and ``c_d`` in its
    ``surface``); the context's ``spec`` is that entry."""

    def compute(context: Any) -> Any:
        spec = context["spec"]
        source = spec.get("surface", {}) if name in ("c1", "c", "c_d") else spec
        return source.get(name, fallback)

    return RuntimeDefault("the scenario's", compute)


def _gain(name: str, low: float, high: float) -> ParameterSpec:
    kind = ParameterType.PARAMETER_DOUBLE
    return ParameterSpec(
        name, kind, _scenario_gain(name), f"tuning gain {name}", low, high, read_only=False, live=True
    )


#: The live-tunable gains of the sliding-mode controllers; each is declared when the chosen
#: controller's scenario entry has it (``c_d`` along with ``c``).
GAIN_SPECS = {
    spec.name: spec
    for spec in (
        _gain("k_s", 1e-6, 1e5),
        _gain("alpha", 1e-6, 1e5),
        _gain("eta", 0.0, 1e5),
        _gain("c1", 1e-6, 1e5),
        ParameterSpec(
            "c",
            ParameterType.PARAMETER_DOUBLE_ARRAY,
            _scenario_gain("c"),
            "sliding surface row c (sigma = c (x-hat - x_ref) + c_d d-hat)",
            -1e5,
            1e5,
            read_only=False,
            live=True,
        ),
        ParameterSpec(
            "c_d",
            ParameterType.PARAMETER_DOUBLE,
            _scenario_gain("c_d", 0.0),
            "sliding surface weight of d-hat",
            -1e5,
            1e5,
            read_only=False,
            live=True,
        ),
    )
}


@dataclass(frozen=True)
class GeneratorParameters:
    """reference_generator: the joint of r and the profiles that override the scenario's."""

    output_joint: str = parameter(PLANT_OUTPUT_JOINT, "joint name of y and r")
    setpoint_profile: str = parameter("", "YAML profile of r(t); empty = the scenario's")
    disturbance_profile: str = parameter("", "YAML profile of w(t); empty = the scenario's")


@dataclass(frozen=True)
class GeneratorRealtimeParameters:
    """reference_generator in real time only."""

    realtime_rate_hz: float = parameter(
        100.0, "real time: publish rate of r and w", low=0.1, high=20000.0, unit="Hz"
    )


@dataclass(frozen=True)
class RecorderParameters:
    """recorder: the bag, what goes into it, how often it reaches the disk."""

    output: str = parameter("", "bag folder (default: bags/recorder_<date>_<time>)")
    storage: str = parameter("mcap", "bag storage", choices=tuple(STORAGES))
    overwrite: bool = parameter(False, "replace an existing bag at output")
    topics: tuple[str, ...] = parameter(
        DEFAULT_TOPICS, "topics to record (relative names resolve in this node's namespace)"
    )
    flush_period: float = parameter(
        0.1,
        "write a complete chunk to disk this often (a short period keeps each flush, and what a"
        " killed recorder can lose, small)",
        low=0.01,
        high=60.0,
        unit="s",
        read_only=False,
    )
    finish_timeout: float = parameter(
        5.0,
        "on SIGINT/SIGTERM: take pending messages for at most",
        low=0.1,
        high=600,
        unit="s",
        read_only=False,
    )
    intra_process: bool = parameter(
        True,
        "take a topic from its publishers in this process directly (no DDS round trip) when"
        " every publisher of it is in this process",
    )
    topic_wait: float = parameter(
        10.0,
        "subscribe to ground_truth (the simulator's start signal, required_recorders) only once every"
        " other topic is subscribed, or after this long",
        low=0.0,
        high=600.0,
        unit="s",
        read_only=False,
    )
    scenario: str = parameter("", "scenario of the run (stored in the bag's metadata)")
    controller: str = parameter("", "controller of the run (stored in the bag's metadata)")
    timing: str = parameter("", "timing of the run (stored in the bag's metadata)")


@dataclass(frozen=True)
class BridgeMode:
    """hardware_bridge: declared first (the scheduling defaults follow the timing)."""

    autostart: bool = parameter(
        True,
        "configure and activate by itself once the driver is there (false: wait for a lifecycle "
        "manager's transitions)",
    )
    timing: str = parameter("realtime", "realtime (hardware) or lockstep", choices=TIMING_MODES)


def _off(default: float, high: float, description: str, unit: str) -> Any:
    """A watchdog or limit of the bridge that 0 turns off."""
    return parameter(default, f"{description} (0 = off)", low=0.0, high=high, unit=unit)


@dataclass(frozen=True)
class BridgeParameters:
    """hardware_bridge: joints, calibration, safety limits, the driver's topics."""

    rate_hz: float = parameter(1000.0, "forwarding rate", low=1.0, high=20000.0, unit="Hz")
    output_joint: str = parameter("servo", "joint name of theta in measurement")
    input_joint: str = parameter("motor", INPUT_JOINT)
    theta_joint: str = parameter("servo", "driver joint of the motor angle")
    alpha_joint: str = parameter("tip", "driver joint of the tip deflection ('' = no deflection sensor)")
    theta_units: str = parameter("rad", "driver units of theta", choices=THETA_UNITS)
    theta_counts_per_rev: int = parameter(4096, "encoder counts per revolution", low=1, high=10**9)
    theta_offset: float = parameter(
        0.0, "driver reading at theta = 0", low=-1e12, high=1e12, unit="driver units"
    )
    theta_sign: float = parameter(1.0, "+1 or -1: direction of the driver's axis", low=-1.0, high=1.0)
    alpha_units: str = parameter("rad", "driver units of alpha", choices=ALPHA_UNITS)
    alpha_gain: float = parameter(1.0, "volts: rad per V of the strain gauge (K_GAGE)", low=-1e6, high=1e6)
    alpha_offset: float = parameter(
        0.0, "driver reading at alpha = 0", low=-1e12, high=1e12, unit="driver units"
    )
    alpha_sign: float = parameter(1.0, "+1 or -1: direction of the driver's axis", low=-1.0, high=1.0)
    voltage_limit: float = parameter(10.0, "|u| limit (DAC range)", low=0.01, high=1000.0, unit="V")
    slew_rate: float = _off(0.0, 1e9, "largest change of the voltage", "V/s")
    command_timeout: float = _off(0.05, 60.0, "0 V after this long without a command", "s")
    measurement_timeout: float = _off(0.05, 60.0, "fault after this long without data", "s")
    max_theta_jump: float = _off(0.2, 1e3, "fault on |d theta| between samples above", "rad")
    max_alpha_jump: float = _off(0.2, 1e3, "fault on |d alpha| between samples above", "rad")
    theta_min: float = parameter(-1.5, "soft limit: least theta", low=-1e9, high=1e9, unit="rad")
    theta_max: float = parameter(1.5, "soft limit: largest theta", low=-1e9, high=1e9, unit="rad")
    alpha_limit: float = _off(0.3, 1e3, "soft limit: largest |alpha|", "rad")
    driver_state_topic: str = parameter("driver/joint_states", "driver JointState")
    command_topic: str = parameter("forward_command_controller/commands", "driver voltage command topic")
    command_type: str = parameter(COMMAND_TYPES[0], "driver command message type", choices=COMMAND_TYPES)
    publish_joint_states: bool = parameter(True, "publish the calibrated joint_states (servo, tip)")
    applied_voltage: str = parameter(
        APPLIED_VOLTAGE[0],
        "the voltage in measurement's effort: 'driver_effort' = the effort of theta_joint in the "
        "driver's JointState, which must be the voltage it applied [V] (exact; the forwarded "
        "voltage while the driver gives none); 'forwarded' = the last voltage forwarded when the "
        "sample arrives (exact in lockstep, and in real time with actuation_delay_samples >= 1 for a "
        "driver that applies a voltage from its next tick; with 0 one period early "
        "whenever the loop latency is close to the period, which destabilised the SLFM loop here)",
        choices=APPLIED_VOLTAGE,
    )
    actuation_delay_samples: int = parameter(
        1,
        "real time: a command goes to the driver with the driver's sample this many samples after "
        "the one it answers (a constant actuation delay; 0 = as it arrives, jittering with the "
        "loop's latency); lockstep forwards each command as it arrives",
        low=0,
        high=100,
    )
    single_command_source: bool = parameter(
        True,
        "accept command from one publisher only, the first seen after activation (told by its "
        "GID); the others' commands are refused, logged and counted on /diagnostics",
    )


#: The loop topics the live view serves by default (everything the loop publishes).
LIVE_TOPICS = tuple(t for t in DEFAULT_TOPICS if not t.startswith("/"))
LIVE_RELIABILITY = ("best_effort", "reliable")


@dataclass(frozen=True)
class LiveViewParameters:
    """live_view: the Foxglove WebSocket server, what it serves, whose gains it shows."""

    port: int = parameter(
        8765, "WebSocket port (0 = any free one; the log and /diagnostics say which)", low=0, high=65535
    )
    host: str = parameter("127.0.0.1", "address to listen on (0.0.0.0 = every interface)")
    topics: tuple[str, ...] = parameter(
        LIVE_TOPICS, "loop topics to serve (relative names resolve in this node's namespace)"
    )
    decimation: int = parameter(
        1,
        "serve every n-th message of each topic, and /tf from every n-th joint_states (1 = full rate)",
        low=1,
        high=100000,
    )
    reliability: str = parameter(
        "best_effort",
        "QoS of the subscriptions, always volatile and keep-last (no publisher ever waits for this "
        "node): best_effort costs a publisher no resends; reliable gets every lockstep sample",
        choices=LIVE_RELIABILITY,
    )
    queue_depth: int = parameter(1000, "history of each subscription", low=1, high=100000)
    finish_timeout: float = parameter(
        2.0,
        "on SIGINT/SIGTERM: serve what the subscriptions still hold for at most",
        low=0.0,
        high=600.0,
        unit="s",
    )
    message_backlog: int = parameter(
        1024, "messages queued for each viewer: a slow viewer loses its oldest", low=1, high=10**7
    )
    tf: bool = parameter(True, "serve /tf of the URDF's joints, computed from joint_states")
    controller_node: str = parameter(
        "controller", "node whose live parameters the parameter panel shows and sets ('' = none)"
    )
    parameter_timeout: float = parameter(
        2.0, "longest wait for the answer to a parameter set", low=0.1, high=60.0, unit="s"
    )
    topic_wait: float = parameter(
        10.0,
        "subscribe to ground_truth (a lockstep simulator's start signal, required_recorders) only "
        "once every other topic has a publisher, or after this long",
        low=0.0,
        high=600.0,
        unit="s",
    )
    wait_for_viewer: bool = parameter(
        False,
        "also hold the ground_truth subscription until a viewer subscribes to a channel (a lockstep "
        "simulator counting this node in required_recorders then starts once someone watches)",
    )


@dataclass(frozen=True)
class Srv02DriverParameters:
    """srv02_driver: the card, its channels, the sample rate, the topics and the 0 V rules."""

    autostart: bool = parameter(
        True,
        "open the card, start sampling and apply commands by itself (false: wait for a lifecycle "
        "manager's configure and activate)",
    )
    board_type: str = parameter("q2_usb", "HIL board type, as HIL.open takes it (q2_usb, q8_usb, ...)")
    board_identifier: str = parameter("0", "HIL board identifier (the first card of its type: 0)")
    encoder_channel: int = parameter(0, "encoder input of theta (the SRV02's load shaft)", low=0, high=63)
    gauge_channel: int = parameter(0, "analog input of the flexgauge (alpha, in volts)", low=0, high=63)
    motor_channel: int = parameter(0, "analog output to the amplifier", low=0, high=63)
    rate_hz: float = parameter(
        1000.0, "sample rate of the card's hardware clock", low=1.0, high=20000.0, unit="Hz"
    )
    buffer_seconds: float = parameter(
        0.1, "the reader task's buffer (samples the loop may fall behind)", low=0.002, high=10.0, unit="s"
    )
    reset_encoder: bool = parameter(True, "set the encoder to 0 counts at start (theta = 0 where the arm is)")
    voltage_limit: float = parameter(
        10.0, "|u| written to the DAC is clipped to this (its range)", low=0.01, high=10.0, unit="V"
    )
    command_timeout: float = parameter(
        0.1, "write 0 V when no command came for this long", low=0.001, high=60.0, unit="s"
    )
    watchdog_timeout: float = parameter(
        0.1,
        "the card's own watchdog: it drives the output to 0 V when the driver has not reloaded it "
        "for this long (the process died or hung); 0 = not armed",
        low=0.0,
        high=60.0,
        unit="s",
    )
    state_topic: str = parameter(
        "srv02/joint_states", "raw JointState out (counts, gauge volts, effort = V held)"
    )
    command_topic: str = parameter("srv02/motor_voltage", "voltage command in")
    command_type: str = parameter(COMMAND_TYPES[1], "command message type", choices=COMMAND_TYPES)
    theta_joint: str = parameter("servo", "joint name of theta (encoder counts)")
    alpha_joint: str = parameter("tip", "joint name of alpha (gauge volts)")
