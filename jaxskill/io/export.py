"""Write a :class:`jaxskill.io.Recording` out as a ROS 2 bag, each stream at its own device rate.

The inverse of :func:`jaxskill.io.from_rosbag`, for tests, demonstrations and for handing a synthetic
experiment to ROS tools. A lab records each device on its own clock (Srivastava 2025, "Physics-Informed
Multimodal Framework for Estimating Human Arm Endpoint Impedance During Physical Human-Robot Interaction",
MSc thesis, TU Delft: sEMG ~2 kHz, motion capture 240 Hz, robot 200 Hz, F/T sensor 1 kHz, the
:data:`DEVICE_RATES`). :func:`to_rosbag` samples every field of a recording (simulate it at a rate that
all device rates divide, e.g. 6 kHz, and each stream is an exact subsample; otherwise it is interpolated
linearly) and writes

* ``force`` -> geometry_msgs/WrenchStamped (torque 0), ``position`` -> geometry_msgs/PoseStamped
  (identity orientation), ``joint_angles`` -> sensor_msgs/JointState (``q1..qJ``), ``emg`` ->
  std_msgs/Float32MultiArray (one message per sample, no header: the bag receive time is its stamp),
  ``command`` -> geometry_msgs/Vector3Stamped, and the perturbation events -> geometry_msgs/Vector3Stamped,
  one per onset, whose vector is the signed unit direction.

``offsets`` gives a device a clock that runs ahead by that many seconds (its stamps are true time plus
the offset), to exercise the ``offsets`` correction of :func:`~jaxskill.io.from_rosbag`; ``latency``
delays the bag receive times of the header-stamped messages.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .outputs import check_output, staged_dir
from .recording import Recording, validate

__all__ = ["to_rosbag", "DEFAULT_TOPICS", "DEVICE_RATES"]

DEFAULT_TOPICS = {"force": "/ft/wrench", "position": "/tool/pose", "joint_angles": "/joint_states",
                  "emg": "/emg", "command": "/perturbation/command", "events": "/perturbation/events"}
# Srivastava 2025's devices (Hz): F/T sensor, motion capture, robot joint states and command, sEMG
DEVICE_RATES = {"force": 1000.0, "position": 240.0, "joint_angles": 200.0, "emg": 2000.0, "command": 200.0}

_NS = 1_000_000_000
_ROLES = ("force", "position", "joint_angles", "emg", "command")


def _sample(t_src: np.ndarray, v: np.ndarray, fs_src: float, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """``(t, v)`` at ``rate`` over the source span: every k-th sample when ``fs_src / rate`` is an
    integer k, else linear interpolation at ``t0 + i / rate``."""
    ratio = fs_src / rate
    if abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1:
        k = int(round(ratio))
        return t_src[::k], v[::k]
    n = int(math.floor((t_src[-1] - t_src[0]) * rate + 1e-9)) + 1
    t = t_src[0] + np.arange(n) / rate
    return t, np.stack([np.interp(t, t_src, v[:, c]) for c in range(v.shape[1])], axis=1)


def to_rosbag(rec: Recording, path, *, rates: dict[str, float] | None = None,
              offsets: dict[str, float] | None = None, topics: dict[str, str] | None = None,
              t0: float = 1_700_000_000.0, latency: float = 0.0, storage: str = "sqlite3",
              overwrite: bool = False) -> Path:
    """Write ``rec`` as a ROS 2 bag directory.

    Args:
        rec: a recording (``position``, ``force``; ``joint_angles``, ``emg``, ``command`` and the events
            are written when present).
        path: the bag directory to create (it must not exist, unless it is a bag this function wrote
            and ``overwrite``).
        rates: role -> device rate in Hz (default :data:`DEVICE_RATES`; a role missing from the dict
            keeps the recording's own rate). The stream is sampled from the recording's clock.
        offsets: role -> s that device's clock runs ahead (stamps = true time + offset), e.g.
            ``{"emg": 0.05}``. Events follow the ``command`` device (the robot's clock).
        topics: role -> topic (default :data:`DEFAULT_TOPICS`).
        t0: the epoch time (s) of ``rec.time == 0`` on the true clock.
        latency: s between a header stamp and its bag receive time (transport delay).
        storage: ``"sqlite3"`` or ``"mcap"``.
        overwrite: replace an existing ``path`` that is an earlier bag of this function (its
            ``.jaxskill-output.json`` marker says so); anything else there is refused all the same.

    Returns:
        ``path``. The bag is written to a temporary directory beside ``path`` and renamed into place
        (an old bag is set aside first and deleted last), so a failure leaves the old bag or nothing.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    validate(rec, source="to_rosbag: rec")
    path = Path(path)
    if storage not in ("sqlite3", "mcap"):
        raise ValueError(f"storage must be 'sqlite3' or 'mcap', got {storage!r}.")
    check_output(path, kind="rosbag", force=overwrite, what="bag")
    rates = dict(DEVICE_RATES if rates is None else rates)
    topics = {**DEFAULT_TOPICS, **(topics or {})}
    offsets = dict(offsets or {})
    _check_args(rates, offsets, topics, latency)
    with staged_dir(path, "rosbag", create=False) as bag:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        with Writer(bag, version=8, storage_plugin=plugin) as w:
            _write(w, rec, rates, offsets, topics, t0, latency)
    return path


def _check_args(rates: dict, offsets: dict, topics: dict, latency: float) -> None:
    for name, d in (("rates", rates), ("offsets", offsets), ("topics", topics)):
        bad = [k for k in d if k not in _ROLES + (("events",) if name == "topics" else ())]
        if bad:
            raise ValueError(f"{name}: unknown role(s) {bad}; expected some of {list(_ROLES)}.")
    for k, r in rates.items():
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise ValueError(f"rates[{k!r}] must be a positive rate in Hz, got {r!r}.")
    if latency < 0:
        raise ValueError(f"latency must be >= 0 s, got {latency!r}.")


def _write(w, rec: Recording, rates: dict, offsets: dict, topics: dict, t0: float, latency: float) -> None:
    """Write every stream of ``rec`` (and its events) through the open rosbag2 writer ``w``."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    g = ts.types
    V3, Q, P = g["geometry_msgs/msg/Vector3"], g["geometry_msgs/msg/Quaternion"], g["geometry_msgs/msg/Point"]
    Header, Time = g["std_msgs/msg/Header"], g["builtin_interfaces/msg/Time"]
    # Stamps from sample indices in float64: the float32 ``rec.time`` of a long trial is off by ~1e-7 s.
    t_main = float(rec.time[0]) + np.arange(rec.time.shape[0]) / rec.fs
    base_ns = int(round(t0 * _NS))

    def ns(t):  # true-clock s (relative to t0) -> integer epoch ns
        return base_ns + int(round(t * _NS))

    def header(stamp_ns, frame):
        return Header(stamp=Time(sec=stamp_ns // _NS, nanosec=stamp_ns % _NS), frame_id=frame)

    identity = Q(x=0.0, y=0.0, z=0.0, w=1.0)
    zero = V3(x=0.0, y=0.0, z=0.0)
    n_joint = 0 if rec.joint_angles is None else int(rec.joint_angles.shape[1])
    joint_names = [f"q{i + 1}" for i in range(n_joint)]
    makers = {
        "force": ("geometry_msgs/msg/WrenchStamped", lambda h, v: g["geometry_msgs/msg/WrenchStamped"](
            header=h, wrench=g["geometry_msgs/msg/Wrench"](force=V3(x=v[0], y=v[1], z=v[2]), torque=zero))),
        "position": ("geometry_msgs/msg/PoseStamped", lambda h, v: g["geometry_msgs/msg/PoseStamped"](
            header=h, pose=g["geometry_msgs/msg/Pose"](position=P(x=v[0], y=v[1], z=v[2]), orientation=identity))),
        "joint_angles": ("sensor_msgs/msg/JointState", lambda h, v: g["sensor_msgs/msg/JointState"](
            header=h, name=joint_names, position=np.asarray(v, np.float64), velocity=np.zeros(0),
            effort=np.zeros(0))),
        "command": ("geometry_msgs/msg/Vector3Stamped", lambda h, v: g["geometry_msgs/msg/Vector3Stamped"](
            header=h, vector=V3(x=v[0], y=v[1], z=v[2]))),
    }
    sources = {"force": rec.force, "position": rec.position, "joint_angles": rec.joint_angles,
               "command": rec.command}
    for role, arr in sources.items():
        if arr is None:
            continue
        mt, make = makers[role]
        t, v = _sample(t_main, np.asarray(arr, np.float64), rec.fs, rates.get(role, rec.fs))
        conn = w.add_connection(topics[role], mt, typestore=ts)
        off = offsets.get(role, 0.0)
        lat = int(round(latency * _NS))
        for ti, vi in zip(t, v):
            st = ns(ti + off)
            w.write(conn, st + lat, ts.serialize_cdr(make(header(st, "world"), vi.tolist()), mt))
    if rec.emg is not None:
        te = t_main if rec.emg_time is None else (
            float(rec.emg_time[0]) + np.arange(rec.emg_time.shape[0]) / rec.emg_rate)
        t, v = _sample(te, np.asarray(rec.emg, np.float64), rec.emg_rate, rates.get("emg", rec.emg_rate))
        mt = "std_msgs/msg/Float32MultiArray"
        conn = w.add_connection(topics["emg"], mt, typestore=ts)
        off = offsets.get("emg", 0.0)
        M, layout = g[mt], g["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        for ti, vi in zip(t, v.astype(np.float32)):
            w.write(conn, ns(ti + off), ts.serialize_cdr(M(layout=layout, data=vi), mt))
    if rec.event_time is not None:
        mt = "geometry_msgs/msg/Vector3Stamped"
        conn = w.add_connection(topics["events"], mt, typestore=ts)
        off = offsets.get("command", 0.0)
        for te_, a, sg in zip(np.asarray(rec.event_time, np.float64), np.asarray(rec.event_axis),
                              np.asarray(rec.event_sign)):
            d = np.zeros(3)
            d[int(a)] = float(sg)
            st = ns(te_ + off)
            w.write(conn, st, ts.serialize_cdr(makers["command"][1](header(st, "world"), d.tolist()), mt))
