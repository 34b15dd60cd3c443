"""MAVLink 2 codec: SI quantities ↔ messages, pure (no sockets, no clock).

Frames and units (docs/design.md §2): positions in the NED world frame (m), attitude as
the rotation ``R`` body(FRD)→NED, body velocity ``v1`` (m/s) and body rates
``v2`` (rad/s) in FRD. Wire units are converted here and nowhere else:

================================  ===========================================
message / field                   wire unit → SI
================================  ===========================================
ATTITUDE roll, pitch, yaw         float32 rad (ZYX Euler) → ``R = Rzyx``
ATTITUDE_QUATERNION q1..q4        float32 [w, x, y, z], Hamilton, body→NED → R
ATTITUDE* rollspeed..             float32 rad/s, body → v2
LOCAL_POSITION_NED x, y, z        float32 m, NED → η1
LOCAL_POSITION_NED vx, vy, vz     float32 m/s, NED → ``v1 = Rᵀ v_ned``
HIGHRES_IMU x/y/zgyro             float32 rad/s, body → v2
RAW_IMU, SCALED_IMU* gyro         int16 mrad/s (as ArduSub sends) → rad/s
SCALED_PRESSURE press_abs         float32 hPa; ``p = 1013.25 + ρ g depth / 100``
time_boot_ms / time_usec          uint32 ms / uint64 µs → s
HIL_ACTUATOR_CONTROLS controls    float32 normalised [-1, 1], index = channel − 1
================================  ===========================================

Decoding validates every sample: a non-finite or out-of-range field raises
:class:`SampleRejected` (with a short ``reason`` for counters), so nothing
non-finite enters the autopilot. Encoding refuses non-finite sensor values
(:class:`CodecError`) and sanitises actuator commands (non-finite → 0, clipped to
[-1, 1]), so NaN never reaches the wire.

The lockstep frame marker is HIGHRES_IMU: every message of one sensor frame
carries the same time and HIGHRES_IMU is sent last (see :mod:`hil_plant.server`).
"""
from __future__ import annotations

import math
import unicodedata
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from auv.frames import euler_from_rot, quat_from_rot, rot_from_quat, rot_zyx

__all__ = [
    "mavlink2", "CodecError", "SampleRejected", "Parser", "new_codec", "pack",
    "SensorFrame", "AttitudeSample", "PositionSample", "RateSample", "DepthSample", "ActuatorCommand",
    "sensor_messages", "decode_sensor", "body_velocity", "depth_to_pressure_hPa", "pressure_to_depth_m",
    "encode_actuator_controls", "decode_actuator_controls", "controls_by_channel", "normalised_by_channel",
    "set_message_interval", "request_data_stream", "arm_disarm", "command_ack", "statustext",
    "statustext_chunks", "statustext_ascii", "STATUSTEXT_LEN", "STATUSTEXT_MAX_CHUNKS", "STATUSTEXT_MAX_BYTES",
    "heartbeat", "vehicle_heartbeat", "sys_status", "frame_time_s", "MSG_ID", "MSG_NAME", "FRAME_MARKER",
    "SENSOR_MESSAGES", "N_CONTROLS", "encode_lockstep_sync", "LOCKSTEP_SYNC_FLAG", "SYNC_COUNT_MODULUS",
]

RHO_WATER_KGPM3 = 1025.0  #: sea water density used for depth ↔ pressure, kg/m³
G_MPS2 = 9.80665  #: standard gravity, m/s²
P_SURFACE_HPA = 1013.25  #: atmospheric pressure at the surface, hPa
N_CONTROLS = 16  #: HIL_ACTUATOR_CONTROLS channels

MAX_POSITION_M = 1e5  #: |η1| component accepted, m
MAX_SPEED_MPS = 100.0  #: |v_ned| component accepted, m/s
MAX_RATE_RADPS = 50.0  #: |v2| component accepted, rad/s
QUAT_NORM_TOL = 1e-2  #: accepted | ‖q‖ − 1 | (float32 wire quantisation is ~1e-7)
ANGLE_TOL_RAD = 1e-3  #: slack on the Euler ranges (float32 of π rounds above π)
MAX_PRESSURE_HPA = 2e6  #: about 20 km of water; anything above is a wire fault
_F32_MAX = 3.4028234663852886e38

FRAME_MARKER = "HIGHRES_IMU"  #: last message of a sensor frame (lockstep)
SENSOR_MESSAGES = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SCALED_PRESSURE", "RAW_IMU",
                   "SYS_STATUS", "HIGHRES_IMU")
"""Every stream the plant can send, in the order a frame is sent (marker last)."""

MSG_ID: dict[str, int] = {name: getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in (
    *SENSOR_MESSAGES, "HEARTBEAT", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIL_ACTUATOR_CONTROLS")}
MSG_NAME: dict[int, str] = {v: k for k, v in MSG_ID.items()}

_HIGHRES_GYRO_BITS = 0b111000  # fields_updated: xgyro, ygyro, zgyro
_HIGHRES_ACC_BITS = 0b000111
_HIGHRES_ABS_PRESSURE_BIT = 1 << 9


class CodecError(ValueError):
    """A value cannot be encoded (non-finite, or outside its wire type)."""


class SampleRejected(ValueError):
    """A received message carries an unusable value; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# ------------------------------------------------------------------ framing


def new_codec(system_id: int, component_id: int) -> mavlink2.MAVLink:
    """A MAVLink 2 encoder/decoder state (sequence number, ids); no file attached."""
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def pack(mav: mavlink2.MAVLink, msg: mavlink2.MAVLink_message) -> bytes:
    """Serialise ``msg`` with ``mav``'s ids and advance its sequence number."""
    try:
        buf = msg.pack(mav)
    except Exception as exc:  # struct.error for an out-of-range field
        raise CodecError(f"cannot pack {msg.get_type()}: {exc}") from None
    mav.seq = (mav.seq + 1) % 256
    return bytes(buf)


@dataclass
class ParserStats:
    bad_frames: int = 0  # wrong CRC, bad prefix, bad length
    truncated: int = 0  # a datagram ending inside a frame
    unknown: int = 0  # valid frame, message id not in the dialect


class Parser:
    """Bytes → MAVLink messages, counting what it drops.

    Parameters
    ----------
    datagram : bool
        True for UDP: every :meth:`feed` is one datagram and a frame never spans
        two (a truncated tail is dropped and counted, so it cannot corrupt the
        next datagram). False for byte streams (TCP, serial).
    """

    def __init__(self, datagram: bool = True):
        self.datagram = datagram
        self.mav = new_codec(0, 0)
        self.stats = ParserStats()

    def feed(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        mav = self.mav
        out: list = []
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # robust parsing should not raise; never let garbage crash the caller
            msgs = []
            self.stats.bad_frames += 1
            self._reset()
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.stats.bad_frames += 1
            elif kind.startswith("UNKNOWN"):
                self.stats.unknown += 1
            else:
                out.append(m)
        if self.datagram and mav.buf_len() > 0:
            self.stats.truncated += 1
            self._reset()
        return out

    def _reset(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False


# ------------------------------------------------------------------ conversions


def depth_to_pressure_hPa(depth_m: float) -> float:
    """Absolute pressure (hPa) at ``depth_m`` below the surface: ``1013.25 + ρ g d / 100``."""
    return P_SURFACE_HPA + RHO_WATER_KGPM3 * G_MPS2 * depth_m / 100.0


def pressure_to_depth_m(press_abs_hPa: float) -> float:
    """Inverse of :func:`depth_to_pressure_hPa` (m, positive down)."""
    return (press_abs_hPa - P_SURFACE_HPA) * 100.0 / (RHO_WATER_KGPM3 * G_MPS2)


def body_velocity(R: np.ndarray, vel_ned_mps: np.ndarray) -> np.ndarray:
    """``v1 = Rᵀ v_ned`` (m/s, body FRD) from the NED velocity and ``R`` body→NED."""
    return R.T @ vel_ned_mps


def _time_boot_ms(t_s: float) -> int:
    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise CodecError(f"time {t_s!r} s not encodable")
    return int(round(t_s * 1e3)) & 0xFFFFFFFF


def _time_usec(t_s: float) -> int:
    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise CodecError(f"time {t_s!r} s not encodable")
    return int(round(t_s * 1e6))


def _f32(name: str, values: Iterable[float]) -> list[float]:
    out = [float(v) for v in values]
    for v in out:
        if not (math.isfinite(v) and abs(v) < _F32_MAX):
            raise CodecError(f"{name}: {v!r} is not a finite float32")
    return out


def _i16(values: Iterable[float]) -> list[int]:
    return [max(-32768, min(32767, int(round(v)))) for v in values]


# ------------------------------------------------------------------ plant side: SI → messages


@dataclass(frozen=True)
class SensorFrame:
    """One sensor sample as the vehicle reports it (SI).

    Attributes
    ----------
    time_s : float
        Vehicle time (s since boot; plant time in HIL).
    pos_ned_m : (3,) NED position η1, m.
    R : (3, 3) attitude, body FRD → NED.
    vel_body_mps : (3,) body velocity v1, m/s.
    rate_body_radps : (3,) body rates v2, rad/s.
    depth_m : float
        Depth below the surface (m, positive down) for SCALED_PRESSURE.
    """

    time_s: float
    pos_ned_m: np.ndarray
    R: np.ndarray
    vel_body_mps: np.ndarray
    rate_body_radps: np.ndarray
    depth_m: float


def sensor_messages(f: SensorFrame, names: Iterable[str]) -> list[mavlink2.MAVLink_message]:
    """The requested sensor messages for one frame, in :data:`SENSOR_MESSAGES` order (marker last).

    Raises :class:`CodecError` if any value is non-finite (a diverged plant).
    """
    wanted = set(names)
    ms = _time_boot_ms(f.time_s)
    us = _time_usec(f.time_s)
    rate = _f32("rate_body_radps", f.rate_body_radps)
    R = np.asarray(f.R, float)
    if not np.isfinite(R).all():
        raise CodecError("R: not finite")
    out: list = []
    for name in SENSOR_MESSAGES:
        if name not in wanted:
            continue
        if name == "ATTITUDE":
            roll, pitch, yaw = euler_from_rot(R)
            out.append(mavlink2.MAVLink_attitude_message(ms, roll, pitch, yaw, *rate))
        elif name == "ATTITUDE_QUATERNION":
            q = quat_from_rot(R)
            out.append(mavlink2.MAVLink_attitude_quaternion_message(ms, *(float(v) for v in q), *rate, [0, 0, 0, 0]))
        elif name == "LOCAL_POSITION_NED":
            pos = _f32("pos_ned_m", f.pos_ned_m)
            vel = _f32("vel_ned_mps", R @ np.asarray(f.vel_body_mps, float))
            out.append(mavlink2.MAVLink_local_position_ned_message(ms, *pos, *vel))
        elif name == "SCALED_PRESSURE":
            (p,) = _f32("press_abs_hPa", [depth_to_pressure_hPa(f.depth_m)])
            out.append(mavlink2.MAVLink_scaled_pressure_message(ms, p, 0.0, 1500, 0))
        elif name == "RAW_IMU":
            acc_mg = _i16(1000.0 / G_MPS2 * a for a in _gravity_body(R))
            gyro_mrad = _i16(1000.0 * w for w in rate)
            out.append(mavlink2.MAVLink_raw_imu_message(us, *acc_mg, *gyro_mrad, 0, 0, 0, 0, 0))
        elif name == "SYS_STATUS":
            out.append(sys_status())
        elif name == "HIGHRES_IMU":
            acc = _f32("accel", _gravity_body(R))
            (p,) = _f32("press_abs_hPa", [depth_to_pressure_hPa(f.depth_m)])
            bits = _HIGHRES_ACC_BITS | _HIGHRES_GYRO_BITS | _HIGHRES_ABS_PRESSURE_BIT
            out.append(mavlink2.MAVLink_highres_imu_message(us, *acc, *rate, 0.0, 0.0, 0.0, p, 0.0, 0.0, 15.0,
                                                            bits, 0))
    return out


def _gravity_body(R: np.ndarray) -> np.ndarray:
    """Specific force of a vehicle at rest, body FRD (m/s²): ``Rᵀ [0, 0, −g]`` (accelerometers read −g down)."""
    return -G_MPS2 * R[2, :]


def sys_status() -> mavlink2.MAVLink_sys_status_message:
    sensors = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
    return mavlink2.MAVLink_sys_status_message(sensors, sensors, sensors, 0, 16000, -1, -1, 0, 0, 0, 0, 0, 0)


def vehicle_heartbeat(armed: bool) -> mavlink2.MAVLink_heartbeat_message:
    """HEARTBEAT of the emulated vehicle: MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_GENERIC, HIL enabled."""
    mode = mavlink2.MAV_MODE_FLAG_HIL_ENABLED | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    state = mavlink2.MAV_STATE_ACTIVE if armed else mavlink2.MAV_STATE_STANDBY
    return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC,
                                              mode, 0, state, 3)


def heartbeat(mav_type: int, system_status: int) -> mavlink2.MAVLink_heartbeat_message:
    """HEARTBEAT of a controller (e.g. MAV_TYPE_ONBOARD_CONTROLLER), autopilot MAV_AUTOPILOT_INVALID."""
    return mavlink2.MAVLink_heartbeat_message(mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, system_status, 3)


# ------------------------------------------------------------------ autopilot side: messages → SI


@dataclass(frozen=True)
class AttitudeSample:
    """``R`` body→NED and, when the message carries them, body rates (rad/s)."""

    time_s: float
    R: np.ndarray
    rate_body_radps: np.ndarray
    source: str


@dataclass(frozen=True)
class PositionSample:
    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray


@dataclass(frozen=True)
class RateSample:
    time_s: float
    rate_body_radps: np.ndarray
    source: str


@dataclass(frozen=True)
class DepthSample:
    time_s: float
    depth_m: float
    press_abs_hPa: float


Sample = AttitudeSample | PositionSample | RateSample | DepthSample


def _finite(name: str, values: Sequence[float]) -> np.ndarray:
    for v in values:
        if not math.isfinite(v):
            raise SampleRejected("nonfinite", f"{name} = {list(values)}")
    return np.array(values, dtype=float)


def _bounded(name: str, a: np.ndarray, limit: float) -> np.ndarray:
    if max(abs(float(v)) for v in a) > limit:
        raise SampleRejected("out_of_range", f"{name} = {a.tolist()} beyond ±{limit:g}")
    return a


def _checked3(name: str, x: float, y: float, z: float, limit: float) -> np.ndarray:
    """``_bounded(name, _finite(name, (x, y, z)), limit)`` on the three Python floats before the one array is made:
    the same checks in the same order (non-finite first, then the bound), a third of the cost (every sensor
    message of every frame comes through here)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise SampleRejected("nonfinite", f"{name} = {[x, y, z]}")
    if max(abs(float(x)), abs(float(y)), abs(float(z))) > limit:
        raise SampleRejected("out_of_range", f"{name} = {[float(x), float(y), float(z)]} beyond ±{limit:g}")
    return np.array((x, y, z), dtype=float)


def _gyro_mradps(msg) -> np.ndarray:
    """Body rates (rad/s) of a RAW_IMU or SCALED_IMU* (int16 mrad/s), with the float messages' checks: finite and
    within ±:data:`MAX_RATE_RADPS`. A parsed int16 always passes both (it spans ±32.8 rad/s); a message built in
    code or by another decoder (a log reader, a test) can hold anything, and then the same rules hold."""
    return 1e-3 * _bounded("gyro (mrad/s)", _finite("gyro", (msg.xgyro, msg.ygyro, msg.zgyro)), 1e3 * MAX_RATE_RADPS)


def decode_sensor(msg: mavlink2.MAVLink_message) -> Sample | None:
    """SI sample from a sensor message; None for any other message type.

    Raises
    ------
    SampleRejected
        ``reason`` ``"nonfinite"`` or ``"out_of_range"``.
    """
    kind = msg.get_type()
    if kind == "ATTITUDE_QUATERNION":
        q = _finite("q", (msg.q1, msg.q2, msg.q3, msg.q4))
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > QUAT_NORM_TOL:
            raise SampleRejected("out_of_range", f"‖q‖ = {n:.4g}")
        rate = _checked3("rate", msg.rollspeed, msg.pitchspeed, msg.yawspeed, MAX_RATE_RADPS)
        return AttitudeSample(msg.time_boot_ms * 1e-3, rot_from_quat(q), rate, kind)
    if kind == "ATTITUDE":
        roll, pitch, yaw = _finite("euler", (msg.roll, msg.pitch, msg.yaw))
        if abs(roll) > math.pi + ANGLE_TOL_RAD or abs(yaw) > math.pi + ANGLE_TOL_RAD \
                or abs(pitch) > math.pi / 2 + ANGLE_TOL_RAD:
            raise SampleRejected("out_of_range", f"euler = {roll:.4g}, {pitch:.4g}, {yaw:.4g}")
        rate = _checked3("rate", msg.rollspeed, msg.pitchspeed, msg.yawspeed, MAX_RATE_RADPS)
        return AttitudeSample(msg.time_boot_ms * 1e-3, rot_zyx(roll, pitch, yaw), rate, kind)
    if kind == "LOCAL_POSITION_NED":
        pos = _checked3("pos_ned", msg.x, msg.y, msg.z, MAX_POSITION_M)
        vel = _checked3("vel_ned", msg.vx, msg.vy, msg.vz, MAX_SPEED_MPS)
        return PositionSample(msg.time_boot_ms * 1e-3, pos, vel)
    if kind == "HIGHRES_IMU":
        if (msg.fields_updated & _HIGHRES_GYRO_BITS) != _HIGHRES_GYRO_BITS:
            return None
        rate = _checked3("gyro", msg.xgyro, msg.ygyro, msg.zgyro, MAX_RATE_RADPS)
        return RateSample(msg.time_usec * 1e-6, rate, kind)
    if kind == "RAW_IMU":
        return RateSample(msg.time_usec * 1e-6, _gyro_mradps(msg), kind)
    if kind in ("SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3"):
        return RateSample(msg.time_boot_ms * 1e-3, _gyro_mradps(msg), kind)
    if kind in ("SCALED_PRESSURE", "SCALED_PRESSURE2", "SCALED_PRESSURE3"):  # barometer instances 0, 1, 2
        p = float(msg.press_abs)  # the float64 the array of one used to hold, without the array
        if not math.isfinite(p):
            raise SampleRejected("nonfinite", f"press_abs = {[msg.press_abs]}")
        if not -MAX_PRESSURE_HPA <= p <= MAX_PRESSURE_HPA:
            raise SampleRejected("out_of_range", f"press_abs = {p:.6g} hPa")
        return DepthSample(msg.time_boot_ms * 1e-3, pressure_to_depth_m(p), p)
    return None


def frame_time_s(msg: mavlink2.MAVLink_message) -> float:
    """Time of a frame-marker message (s)."""
    return msg.time_usec * 1e-6


# ------------------------------------------------------------------ actuators


@dataclass(frozen=True)
class ActuatorCommand:
    """A decoded HIL_ACTUATOR_CONTROLS.

    Attributes
    ----------
    time_us : int
        Frame time the command answers (µs; lockstep matches it to the sensor frame).
    controls : (16,) array
        Normalised commands in [-1, 1], index = channel − 1 (non-finite → 0, clipped).
    armed : bool
        ``mode`` has MAV_MODE_FLAG_SAFETY_ARMED (128).
    lockstep : bool
        ``flags`` has HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP (1).
    n_invalid : int
        How many entries were non-finite or outside [-1, 1].
    sync : bool
        A lockstep sync token (:func:`encode_lockstep_sync`): the thruster commands went by another
        route (MAVLink route messages or CAN); ``controls`` carry nothing.
    sync_count : int
        For a sync token: how many CAN RawCommand transfers the sender had issued, modulo 2**24.
    """

    time_us: int
    controls: np.ndarray
    armed: bool
    lockstep: bool
    n_invalid: int
    sync: bool = False
    sync_count: int = 0


def _sanitise(values: Sequence[float]) -> tuple[np.ndarray, int]:
    """``values`` with non-finite entries → 0, clipped to [-1, 1], as float64; and how many were either."""
    out = []
    n = 0
    for v in values:
        v = float(v)
        if not math.isfinite(v):
            v, n = 0.0, n + 1
        elif v > 1.0:
            v, n = 1.0, n + 1
        elif v < -1.0:
            v, n = -1.0, n + 1
        out.append(v)
    return np.array(out, dtype=float), n


def controls_by_channel(u: Sequence[float], channels: Sequence[int]) -> np.ndarray:
    """(16,) controls with ``u[i]`` at index ``channels[i] − 1`` (1-based servo channels)."""
    out = np.zeros(N_CONTROLS)
    for ui, ch in zip(u, channels):
        if not 1 <= ch <= N_CONTROLS:
            raise CodecError(f"channel {ch} outside 1..{N_CONTROLS}")
        out[ch - 1] = ui
    return out


def normalised_by_channel(controls: np.ndarray, channels: Sequence[int]) -> np.ndarray:
    """Inverse of :func:`controls_by_channel`: ``u[i] = controls[channels[i] − 1]``."""
    return np.array([controls[ch - 1] for ch in channels], dtype=float)


def _sanitised_list(values: Sequence[float]) -> list[float]:
    """``_sanitise(values)[0].tolist()`` without the array (16 values a cycle)."""
    out = []
    for v in values:
        v = float(v)
        out.append(0.0 if not math.isfinite(v) else 1.0 if v > 1.0 else -1.0 if v < -1.0 else v)
    return out


def encode_actuator_controls(time_s: float, controls: Sequence[float], armed: bool,
                             lockstep: bool) -> mavlink2.MAVLink_hil_actuator_controls_message:
    """HIL_ACTUATOR_CONTROLS; non-finite entries become 0 and all are clipped to [-1, 1]."""
    c = _sanitised_list(list(controls) + [0.0] * (N_CONTROLS - len(controls)))
    mode = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    flags = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0
    return mavlink2.MAVLink_hil_actuator_controls_message(_time_usec(time_s), c, mode, flags)


LOCKSTEP_SYNC_FLAG = 1 << 32
"""HIL_ACTUATOR_CONTROLS ``flags`` bit of this project (MAVLink defines only bit 0): a lockstep sync token."""
SYNC_COUNT_MODULUS = 1 << 24  #: float32 holds every integer below 2**24 exactly


def encode_lockstep_sync(time_s: float, can_commands: int = 0) -> mavlink2.MAVLink_hil_actuator_controls_message:
    """The lockstep answer of a route whose commands travel by other messages (or on CAN).

    A HIL_ACTUATOR_CONTROLS with ``time_usec`` = the frame answered, ``flags`` =
    LOCKSTEP | :data:`LOCKSTEP_SYNC_FLAG`, ``mode`` *not* armed (a simulator that does
    not know the flag stops its thrusters: safe), ``controls[0]`` = the number of CAN
    RawCommand transfers issued so far modulo 2**24 (0 for MAVLink routes), the rest 0.
    It tells the HIL plant "frame k is answered: everything for it has been sent", so
    that the plant steps on the commands of frame k (see :mod:`hil_plant.server`).
    """
    controls = [float(int(can_commands) % SYNC_COUNT_MODULUS)] + [0.0] * (N_CONTROLS - 1)
    flags = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP | LOCKSTEP_SYNC_FLAG
    return mavlink2.MAVLink_hil_actuator_controls_message(_time_usec(time_s), controls, 0, flags)


def decode_actuator_controls(msg: mavlink2.MAVLink_hil_actuator_controls_message) -> ActuatorCommand:
    sync = bool(msg.flags & LOCKSTEP_SYNC_FLAG)
    if sync:
        raw = float(msg.controls[0])
        count = int(raw) % SYNC_COUNT_MODULUS if math.isfinite(raw) and raw >= 0 else 0
        return ActuatorCommand(time_us=int(msg.time_usec), controls=np.zeros(N_CONTROLS), armed=False,
                               lockstep=bool(msg.flags & mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP),
                               n_invalid=0, sync=True, sync_count=count)
    c, n_bad = _sanitise(msg.controls)
    return ActuatorCommand(
        time_us=int(msg.time_usec), controls=c,
        armed=bool(msg.mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
        lockstep=bool(msg.flags & mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP), n_invalid=n_bad)


# ------------------------------------------------------------------ commands


def _command_long(target_system: int, target_component: int, command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    return mavlink2.MAVLink_command_long_message(target_system, target_component, command, 0, *p)


def set_message_interval(target_system: int, target_component: int, msg_id: int, interval_us: float):
    """COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL (param2: µs, −1 disables, 0 = default)."""
    return _command_long(target_system, target_component, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                         float(msg_id), float(interval_us))


def request_data_stream(target_system: int, target_component: int, stream_id: int, rate_hz: int, start: bool):
    """REQUEST_DATA_STREAM (deprecated, what ArduSub still honours)."""
    return mavlink2.MAVLink_request_data_stream_message(target_system, target_component, stream_id,
                                                        max(0, min(65535, int(rate_hz))), 1 if start else 0)


def arm_disarm(target_system: int, target_component: int, arm: bool):
    """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (param1 1 = arm, 0 = disarm)."""
    return _command_long(target_system, target_component, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
                         1.0 if arm else 0.0)


def command_ack(command: int, result: int, target_system: int = 0, target_component: int = 0):
    return mavlink2.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)


# ------------------------------------------------------------------ STATUSTEXT: one message, or chunks
#
# The text field is 50 bytes. MAVLink 2's extension fields ``id`` and ``chunk_seq`` carry a longer text
# (common.xml: ``id`` ≠ 0 groups the chunks, 0 = the only chunk; ``chunk_seq`` counts from 0; "any null
# character in the text field is taken to mean this was the last chunk"). What the receivers do, read from
# their source:
#
# * MAVProxy 1.8.75 (``mavproxy_link.py``, ``PendingText``): groups by (source, ``id``); a chunk whose decoded
#   text is not 50 characters long, or ``id`` 0, is the last; the chunks are joined in ``chunk_seq`` order.
# * QGroundControl (``StatusTextHandler::_handleStatusText``): each chunk becomes a QString (UTF-8); one shorter
#   than 50 *characters* ends the text; an empty chunk is shown as " ... ", the marker of a missing one.
# * pymavlink 2.4.50 decodes ``text`` as ASCII (``errors="replace"``), one U+FFFD per non-ASCII byte; its
#   ``mavutil`` does not reassemble (no ``chunk_seq`` in it).
#
# Hence the text is folded to ASCII before it is cut: a UTF-8 character of 2–4 bytes in a middle chunk makes it
# fewer than 50 characters for QGroundControl, which would end the text there, and no character can be split
# across chunks. The fold keeps the symbols our reasons use readable (≤ → "<=", λ → "lambda", ‖ → "||", V̂ → "V",
# é → "e"); anything else becomes "?". A text of exactly 100, 150 or 200 bytes gets one trailing space, so that
# its last chunk holds the NUL that ends it: the spec's alternative, an empty final chunk, is shown by
# QGroundControl as a missing chunk.

STATUSTEXT_LEN = 50  #: bytes in one STATUSTEXT's text field
STATUSTEXT_MAX_CHUNKS = 5  #: chunks of one long text: 249 bytes, the last chunk NUL-terminated
STATUSTEXT_MAX_BYTES = STATUSTEXT_MAX_CHUNKS * STATUSTEXT_LEN - 1
_ELLIPSIS = "..."
_FOLD = {
    "\n": " ", "\t": " ", "≤": "<=", "≥": ">=", "≠": "!=", "≈": "~", "−": "-", "–": "-", "—": "-", "×": "x",
    "·": ".", "÷": "/", "°": " deg", "±": "+/-", "→": "->", "←": "<-", "‖": "||", "‘": "'", "’": "'", "“": '"',
    "”": '"', "µ": "u",
    "α": "alpha", "β": "beta", "γ": "gamma", "Γ": "Gamma", "δ": "delta", "Δ": "Delta", "ε": "eps", "ζ": "zeta",
    "η": "eta", "θ": "theta", "Θ": "Theta", "κ": "kappa", "λ": "lambda", "μ": "mu", "ν": "nu", "ξ": "xi",
    "π": "pi", "ρ": "rho", "σ": "sigma", "Σ": "Sigma", "τ": "tau", "φ": "phi", "Φ": "Phi", "ψ": "psi",
    "ω": "omega", "Ω": "Omega",
}


def statustext_ascii(text: str) -> str:
    """``text`` folded to printable ASCII as STATUSTEXT carries it (see above): the table, then the Unicode
    compatibility decomposition without its combining marks ("²" → "2", "ü" → "u", "…" → "..."), else "?"."""
    out = []
    for ch in text:
        if " " <= ch <= "~":
            out.append(ch)
        elif ch in _FOLD:
            out.append(_FOLD[ch])
        else:
            base = "".join(c for c in unicodedata.normalize("NFKD", ch) if not unicodedata.combining(c))
            out.append(base if all(" " <= c <= "~" for c in base) else "?")  # "" for a lone combining mark
    return "".join(out)


def statustext(severity: int, text: str):
    """One STATUSTEXT (``id`` 0): the text folded to ASCII (:func:`statustext_ascii`) and cut to the field's 50
    bytes. For a longer text use :func:`statustext_chunks`."""
    raw = statustext_ascii(text).encode("ascii")[:STATUSTEXT_LEN]
    return mavlink2.MAVLink_statustext_message(severity, raw, 0, 0)


def statustext_chunks(severity: int, text: str, text_id: int) -> list:
    """STATUSTEXT messages carrying ``text`` whole: one message with ``id`` 0 when it fits in 50 bytes (the same
    as :func:`statustext`), else up to :data:`STATUSTEXT_MAX_CHUNKS` chunks with ``id`` = ``text_id``
    (1..65535; the caller numbers its texts so that two in flight do not mix) and ``chunk_seq`` 0, 1, …, every
    chunk but the last exactly 50 bytes, the last shorter (NUL-terminated). Folded to ASCII first
    (:func:`statustext_ascii`); a text longer than :data:`STATUSTEXT_MAX_BYTES` (249) is cut and ends in "...".
    """
    raw = statustext_ascii(text).encode("ascii")
    if len(raw) <= STATUSTEXT_LEN:
        return [mavlink2.MAVLink_statustext_message(severity, raw, 0, 0)]
    if not 1 <= int(text_id) <= 0xFFFF:
        raise ValueError(f"STATUSTEXT id {text_id}: 1..65535 for a chunked text (0 means a single message)")
    if len(raw) > STATUSTEXT_MAX_BYTES:
        raw = raw[:STATUSTEXT_MAX_BYTES - len(_ELLIPSIS)] + _ELLIPSIS.encode("ascii")
    if len(raw) % STATUSTEXT_LEN == 0:
        raw += b" "  # the last chunk must hold a NUL; an empty chunk reads as a missing one in QGroundControl
    pieces = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
    return [mavlink2.MAVLink_statustext_message(severity, piece, int(text_id), seq)
            for seq, piece in enumerate(pieces)]


# ------------------------------------------------------------------ timing: clock sync and output reports

SERVO_CHANNELS = 16
"""SERVO_OUTPUT_RAW carries outputs 1–16 (9–16 are MAVLink 2 extensions)."""


def timesync_request(ts1_ns: int):
    """TIMESYNC asking the vehicle for its clock: ``tc1 = 0``, ``ts1`` our time (ns)."""
    return mavlink2.MAVLink_timesync_message(0, int(ts1_ns))


def timesync_answer(tc1_ns: int, ts1_ns: int):
    """TIMESYNC answering a request: ``tc1`` our (the vehicle's) time (ns, > 0), ``ts1`` the request's echoed."""
    return mavlink2.MAVLink_timesync_message(max(1, int(tc1_ns)), int(ts1_ns))


def servo_output_raw(time_s: float, pwm_by_channel: dict[int, float]):
    """SERVO_OUTPUT_RAW at vehicle time ``time_s`` (``time_usec`` uint32, wraps after 71.6 min): the PWM (µs,
    rounded) of each output channel 1–16; channels not given are 0 (unused)."""
    raw = [0] * SERVO_CHANNELS
    for ch, v in pwm_by_channel.items():
        if 1 <= ch <= SERVO_CHANNELS:
            raw[ch - 1] = int(round(v)) if v == v else 0
    return mavlink2.MAVLink_servo_output_raw_message(round(time_s * 1e6) & 0xFFFFFFFF, 0, *raw)


_SERVO_FIELDS = tuple(f"servo{i + 1}_raw" for i in range(SERVO_CHANNELS))


def decode_servo_output_raw(msg) -> tuple[int, dict[int, int]]:
    """``(time_usec as sent (uint32), {channel: PWM µs})`` of a SERVO_OUTPUT_RAW (port 0 → channels 1–16, port p
    → 16p+1 …; unused outputs (0) are left out)."""
    base = 16 * int(getattr(msg, "port", 0) or 0)
    out = {}
    for i, name in enumerate(_SERVO_FIELDS, start=1):
        v = getattr(msg, name, 0) or 0
        if v:
            out[base + i] = int(v)
    return int(msg.time_usec), out


def unwrap_us(t_us: int, reference_s: float) -> float:
    """A uint32 µs timestamp as seconds, taking the 2³² µs wrap nearest to ``reference_s`` (s)."""
    span = 2**32 / 1e6
    t = t_us / 1e6
    n = round((reference_s - t) / span)
    return t + n * span


# ------------------------------------------------------------------ plant side: what a vehicle's failsafes read

UINT16_UNKNOWN = 0xFFFF
"""MAVLink's "unknown" / "not a cell" for uint16 voltages (mV)."""

EKF_FLAGS_GOOD = (mavlink2.EKF_ATTITUDE | mavlink2.EKF_VELOCITY_HORIZ | mavlink2.EKF_VELOCITY_VERT
                  | mavlink2.EKF_POS_HORIZ_REL | mavlink2.EKF_POS_VERT_ABS | mavlink2.EKF_PRED_POS_HORIZ_REL)
"""EKF_STATUS_REPORT flags of an ArduSub EKF flying on a DVL and a depth sensor (no GPS: no absolute position)."""
EKF_FLAGS_NO_POSITION = (mavlink2.EKF_ATTITUDE | mavlink2.EKF_VELOCITY_VERT | mavlink2.EKF_POS_VERT_ABS
                         | mavlink2.EKF_CONST_POS_MODE)
"""The same EKF after it lost its position source (the DVL): constant-position mode, attitude and depth only."""


def _mv(voltage_v: float) -> int:
    v = float(voltage_v)
    return 0 if not math.isfinite(v) or v <= 0 else min(UINT16_UNKNOWN - 1, int(round(v * 1000.0)))


def _pct(remaining_pct: float | None) -> int:
    if remaining_pct is None or not math.isfinite(remaining_pct):
        return -1
    return max(0, min(100, int(round(remaining_pct))))


def sys_status_battery(voltage_v: float, remaining_pct: float | None = None) -> mavlink2.MAVLink_sys_status_message:
    """SYS_STATUS of the emulated vehicle (the sensors of :func:`sys_status`) with a battery: ``voltage_battery``
    in mV (clipped to 0–65.534 V), ``battery_remaining`` in % (None: −1, unknown), current unknown (−1)."""
    sensors = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
    return mavlink2.MAVLink_sys_status_message(sensors, sensors, sensors, 0, _mv(voltage_v), -1, _pct(remaining_pct),
                                               0, 0, 0, 0, 0, 0)


def battery_status(voltage_v: float, remaining_pct: float | None = None, battery_id: int = 0):
    """BATTERY_STATUS of a monitor without cell voltages (ArduPilot's analog monitor): the pack voltage in cell 0,
    the other cells ``UINT16_MAX`` (above 65.534 V, the rest in cell 1, as the message's definition says); Li-ion,
    propulsion battery; temperature and currents unknown."""
    v = float(voltage_v)
    mv = int(round(v * 1000.0)) if math.isfinite(v) and v > 0 else 0
    first = min(mv, UINT16_UNKNOWN - 1)
    rest = min(mv - first, UINT16_UNKNOWN - 1)
    cells = [first] + ([rest] if rest else []) + [UINT16_UNKNOWN] * (9 if not rest else 8)
    return mavlink2.MAVLink_battery_status_message(int(battery_id), mavlink2.MAV_BATTERY_FUNCTION_ALL,
                                                   mavlink2.MAV_BATTERY_TYPE_LION, 32767, cells, -1, -1, -1,
                                                   _pct(remaining_pct))


def ekf_status_report(flags: int, variance: float = 0.1):
    """EKF_STATUS_REPORT with ``flags`` (EKF_STATUS_FLAGS) and every normalised variance at ``variance``."""
    v = float(variance)
    return mavlink2.MAVLink_ekf_status_report_message(int(flags), v, v, v, v, 0.0)
