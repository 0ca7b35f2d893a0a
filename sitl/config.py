"""Top-level SITL configuration: the vehicle physics plus how it speaks MAVLink.

``SitlConfig`` is what ``auv-sitl --config FILE`` loads: the ``plant:`` and
``sensors:`` sections (declared in :mod:`sitl.vehicle_config`) and the
``mavlink:`` section declared here (:class:`EndpointConfig`). Defaults follow
ArduSub and ``docs/contracts.md`` sections 3-4, so a missing ``mavlink:``
section gives a vehicle that behaves like a stock ArduSub flight controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from auv_common.pwm import PwmMap
from auv_common.settings import load_yaml, param, section
from sitl.vehicle_config import DEFAULT_VEHICLE_PATH, PlantConfig, SensorConfig

# Highest telemetry rate a message interval may ask for (ArduSub's main loop is 400 Hz).
_MAX_RATE_HZ = 400.0


@dataclass(frozen=True)
class MessageRates:
    """Default telemetry rates, as ArduSub's stream defaults (0 Hz = not sent).

    ``MAV_CMD_SET_MESSAGE_INTERVAL`` changes them at run time; an interval of 0
    returns a message to the rate here. In lockstep mode ``SYSTEM_TIME`` ends
    every frame whatever its rate says.
    """

    heartbeat_hz: float = param(1.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="HEARTBEAT")
    sys_status_hz: float = param(2.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="SYS_STATUS")
    system_time_hz: float = param(
        3.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="SYSTEM_TIME in real-time mode"
    )
    attitude_hz: float = param(10.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="ATTITUDE")
    scaled_pressure2_hz: float = param(
        2.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="SCALED_PRESSURE2 (external Bar30)"
    )
    vfr_hud_hz: float = param(10.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="VFR_HUD")
    global_position_int_hz: float = param(
        3.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="GLOBAL_POSITION_INT"
    )
    servo_output_raw_hz: float = param(
        2.0, lo=0.0, hi=_MAX_RATE_HZ, unit="Hz", doc="SERVO_OUTPUT_RAW"
    )


@dataclass(frozen=True)
class EndpointConfig:
    """Identity, elevator outputs, timeouts and rates of the simulated flight controller."""

    sysid: int = param(1, lo=1, hi=255, doc="vehicle system id")
    compid: int = param(1, lo=1, hi=255, doc="vehicle component id (MAV_COMP_ID_AUTOPILOT1)")
    gcs_sysid: int = param(
        255, lo=1, hi=255, doc="only system id whose RC_CHANNELS_OVERRIDE is obeyed (SYSID_MYGCS)"
    )
    gcs_compid: int = param(
        190, lo=1, hi=255, doc="component id of scenario depth targets (MAV_COMP_ID_MISSIONPLANNER)"
    )
    service_sysid: int = param(1, lo=1, hi=255, doc="target system of scenario depth targets")
    service_compid: int = param(
        191, lo=1, hi=255, doc="target component of scenario depth targets (ONBOARD_COMPUTER)"
    )
    custom_mode: int = param(
        19,
        lo=0,
        hi=2**32 - 1,
        doc="HEARTBEAT custom_mode at start (ArduSub 19 = MANUAL); MAV_CMD_DO_SET_MODE changes it",
    )
    surface_net_buoyancy_n: float = param(
        30.0,
        lo=0.1,
        hi=5000.0,
        unit="N",
        doc="net buoyancy B - W while in SURFACE mode (custom mode 9: the vehicle's ascent, "
        "a dropped weight or a pumped buoyancy engine); the fin is held at trim",
    )
    surface_speed_mps: float = param(
        0.0,
        lo=0.0,
        hi=5.0,
        unit="m/s",
        doc="surge speed in SURFACE mode (0: the propeller stops; at speed with the fin at "
        "trim the Munk moment pitches a torpedo nose-down and positive buoyancy alone "
        "drives it deeper)",
    )
    servo_number: int = param(
        9, lo=1, hi=16, doc="elevator servo for DO_SET_SERVO and SERVO_OUTPUT_RAW (9 = AUX1)"
    )
    servo_function: int = param(
        0,
        lo=-1,
        hi=200,
        doc="SERVOn_FUNCTION of the elevator output (0 disabled or 1 RC passthrough: "
        "DO_SET_SERVO drives it; a motor function such as 33 makes DO_SET_SERVO fail, as ArduSub)",
    )
    thruster_servo: int = param(
        1, lo=0, hi=16, doc="output of the propeller, SERVOn_FUNCTION 33 = Motor1 (0 = none)"
    )
    output_channel_offset: int = param(
        0,
        lo=-8,
        hi=8,
        doc="test knob for a wiring mistake: DO_SET_SERVO n drives output n + offset "
        "(0 = as numbered); fin-check reports it as a wrong channel",
    )
    output_mirrored: bool = param(
        False,
        doc="test knob for a lying output: DO_SET_SERVO drives the output mirrored about its "
        "trim (1600 -> 1400 us) while SERVOn_REVERSED says 0; fin-check reports it reversed",
    )
    command_acks: bool = param(
        True,
        doc="test knob for a silent flight controller: false = COMMAND_LONG is obeyed but "
        "never acknowledged (no COMMAND_ACK); fin-check reports no answer",
    )
    armed: bool = param(
        True, doc="HEARTBEAT armed flag (false: a disarmed vehicle on the bench, for fin-check)"
    )
    rc_channel: int = param(9, lo=1, hi=18, doc="elevator RC_CHANNELS_OVERRIDE channel")
    actuator_index: int = param(
        1, lo=1, hi=6, doc="DO_SET_ACTUATOR param (1-6) that carries the elevator"
    )
    actuator_set: int = param(0, lo=0, hi=255, doc="DO_SET_ACTUATOR param7 (actuator set index)")
    pwm: PwmMap = section(PwmMap, "elevator angle <-> PWM / normalized (SERVOn_*)")
    rc_override_timeout_s: float = param(
        3.0, lo=0.1, hi=120.0, unit="s", doc="override released after this (RC_OVERRIDE_TIME)"
    )
    rates: MessageRates = section(MessageRates, "default telemetry rates")
    max_message_hz: float = param(
        200.0,
        lo=1.0,
        hi=_MAX_RATE_HZ,
        unit="Hz",
        doc="fastest rate SET_MESSAGE_INTERVAL may set (shorter intervals are clamped)",
    )
    frame_hz: float = param(
        20.0, lo=1.0, hi=1000.0, unit="Hz", doc="lockstep frame rate (= the service's tick)"
    )
    lockstep_timeout_s: float = param(
        1.0, lo=0.001, hi=60.0, unit="s", doc="lockstep wall wait for a command (counted)"
    )
    lockstep_spin_s: float = param(
        0.0002,
        lo=0.0,
        hi=0.01,
        unit="s",
        doc="lockstep: poll this long for the command before blocking (0 = block at once)",
    )
    idle_heartbeat_s: float = param(
        1.0, lo=0.05, hi=60.0, unit="s", doc="wall period of HEARTBEAT to --out before the start"
    )
    max_peers: int = param(4, lo=1, hi=64, doc="remembered peers per udpin link (oldest dropped)")
    max_datagram_bytes: int = param(
        1400,
        lo=1,
        hi=65507,
        unit="B",
        doc="messages of one burst share UDP datagrams up to this size, as ArduPilot's UDP "
        "driver sends them (1 = one message per datagram)",
    )
    battery_v: float = param(29.6, lo=0.0, hi=100.0, unit="V", doc="SYS_STATUS voltage (fixed)")
    water_temperature_degc: float = param(
        15.0, lo=-5.0, hi=40.0, unit="degC", doc="SCALED_PRESSURE2 temperature (fixed)"
    )
    home_lat_deg: float = param(
        41.5242, lo=-90.0, hi=90.0, unit="deg", doc="GLOBAL_POSITION_INT latitude (fixed)"
    )
    home_lon_deg: float = param(
        -70.6711, lo=-180.0, hi=180.0, unit="deg", doc="GLOBAL_POSITION_INT longitude (fixed)"
    )

    @property
    def frame_period_s(self) -> float:
        """Simulated time between two lockstep frames."""
        return 1.0 / self.frame_hz


@dataclass(frozen=True)
class SitlConfig:
    """Everything ``auv-sitl`` needs from its vehicle file: physics, sensors, MAVLink."""

    plant: PlantConfig = section(PlantConfig, "vertical-plane plant")
    sensors: SensorConfig = section(SensorConfig, "sensor models")
    mavlink: EndpointConfig = section(EndpointConfig, "MAVLink endpoint (simulated ArduSub)")

    def __post_init__(self) -> None:
        steps = self.plant.physics_hz / self.mavlink.frame_hz
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(
                f"plant.physics_hz ({self.plant.physics_hz:g}) must be a whole multiple of "
                f"mavlink.frame_hz ({self.mavlink.frame_hz:g}) so a frame is whole physics steps"
            )


DEFAULT_CONFIG_PATH: Path = DEFAULT_VEHICLE_PATH


def load_sitl_config(path: str | Path = DEFAULT_CONFIG_PATH) -> SitlConfig:
    """Load a vehicle file (``plant:``, ``sensors:``, ``mavlink:``); errors name file/key/bound."""
    return load_yaml(path, SitlConfig)
