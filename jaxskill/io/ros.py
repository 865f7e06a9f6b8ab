"""Import ROS 1 (``.bag``) and ROS 2 (rosbag2 directory, sqlite3 or mcap) recordings with ``rosbags``."""

from __future__ import annotations

import math

import numpy as np

from .clock import _assemble, _check_exists, _Stream
from .import_report import ImportReport, StreamInfo
from .recording import Recording

__all__ = ["from_rosbag", "bag_topics"]

# role -> accepted message types (rosbags names both ROS 1 and ROS 2 types ``pkg/msg/Type``)
_MSGTYPES = {
    "force": ("geometry_msgs/msg/WrenchStamped",),
    "position": ("geometry_msgs/msg/PoseStamped",),
    "joint_angles": ("sensor_msgs/msg/JointState",),
    "emg": ("std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray"),
    "command": ("geometry_msgs/msg/Vector3Stamped",),
    "events": ("geometry_msgs/msg/Vector3Stamped",),
}


def _norm_type(t: str) -> str:
    parts = t.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else t


def _open_bag(path, wanted=None):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
    try:
        reader.open()
    except Exception as err:  # AnyReaderError, and sqlite3 / struct / yaml errors of damaged files
        want = f"; wanted {wanted}" if wanted else ""
        raise ValueError(f"{path}: not a readable ROS 1 or ROS 2 bag -- truncated or corrupt? "
                         f"({type(err).__name__}: {err}){want}.") from err
    return reader


def bag_topics(path) -> dict[str, tuple[str, int]]:
    """Topics of a ROS 1 / ROS 2 bag: ``{topic: (message type, message count)}`` (counts as the bag's
    index lists them)."""
    path = _check_exists(path)
    reader = _open_bag(path)
    try:
        out: dict[str, tuple[str, int]] = {}
        for c in reader.connections:
            mt, n = out.get(c.topic, (_norm_type(c.msgtype), 0))
            out[c.topic] = (mt, n + int(c.msgcount))
        return out
    finally:
        reader.close()


def from_rosbag(path, topics: dict[str, str], *, clock: str | None = None, fs: float | None = None,
                stamps: str = "header", emg_layout: str = "sample", emg_fs: float | None = None,
                emg_channels: int | None = None, emg_block_stamp: str = "last", emg_clock: str = "own",
                gap_factor: float = 3.0, on_nan: str = "raise", missing: str = "raise",
                align: str = "stamps", offsets: dict[str, float] | None = None,
                protocol: str = "") -> tuple[Recording, ImportReport]:
    """Read a ROS 1 (``.bag``) or ROS 2 (bag directory) recording with ``rosbags``' AnyReader.

    Args:
        path: a ``.bag`` file (ROS 1) or a rosbag2 directory (sqlite3 or mcap).
        topics: role -> topic, e.g. ``{"force": "/ft/wrench", "position": "/tool/pose",
            "joint_angles": "/joint_states", "emg": "/emg"}``. Message types per role:
            ``force``: geometry_msgs/WrenchStamped (``wrench.force``, N; ``wrench.torque`` goes to
            ``report.extra["torque"]``); ``position``: geometry_msgs/PoseStamped (``pose.position``, m;
            the quaternion x y z w goes to ``report.extra["orientation"]``); ``joint_angles``:
            sensor_msgs/JointState (``position``, rad, in the order of the first message's ``name``;
            joint names in ``report.streams["joint_angles"].channels``); ``emg``:
            std_msgs/Float32MultiArray (or Float64MultiArray), V; ``command``: geometry_msgs/Vector3Stamped,
            the commanded perturbation (m or N) -> ``Recording.command``; ``events``:
            geometry_msgs/Vector3Stamped, one message per perturbation onset (``header.stamp``) whose
            ``vector`` points along the signed perturbation direction (axis = its largest component)
            -> ``Recording.event_time/axis/sign``.
        clock: the role whose median rate sets the main clock (default: the fastest measured stream,
            not sEMG or command); ``fs`` (Hz) overrides the rate.
        stamps: ``"header"`` (default) uses ``header.stamp`` -- the acquisition time, free of transport
            and recording latency -- and falls back to the bag receive time for a stream whose stamps are
            all zero (noted in the report); ``"bag"`` always uses the receive time. MultiArray messages
            have no header, so sEMG always uses the receive time.
        emg_layout: ``"sample"``: one message is one sample of all channels (``data`` has C values).
            ``"block"``: one message is a block of samples, row-major ``(samples, channels)``; the channel
            count comes from ``layout.dim[1].size`` or ``emg_channels``; ``emg_fs`` (Hz) is required and
            the message stamp belongs to the block's ``emg_block_stamp`` (``"last"`` or ``"first"``)
            sample, the others spaced by ``1/emg_fs``.
        emg_clock: ``"own"`` (sEMG on its own uniform clock at its median rate or ``emg_fs``) or ``"main"``.
        gap_factor: a step longer than this many median periods is reported as a gap.
        on_nan: ``"raise"`` or ``"interpolate"``; missing: ``"raise"`` or ``"nan"`` (module docstring).
        align: ``"stamps"`` (default: all stamps on one clock) or ``"first"`` (shift each stream so
            its first stamp meets the clock stream's, for unsynchronized device clocks).
        offsets: known clock offsets, role or topic -> s that device's clock runs ahead (e.g.
            ``{"/emg": 0.05}``): subtracted from its stamps (``report.streams[...].correction``).
        protocol: stored as ``Recording.protocol`` (``"sin2"``, ``"pulses"`` or ``""``).

    Returns:
        ``(recording, report)``.

    Raises:
        FileNotFoundError: the path does not exist. ValueError: an unknown role, a topic not in the bag
        (the message lists the bag's topics and types), an empty stream, a truncated or corrupt bag
        (fewer messages than its index lists, or unreadable records), NaN values (unless
        ``on_nan="interpolate"``). TypeError: a topic of the wrong message type.
    """
    path = _check_exists(path)
    if stamps not in ("header", "bag"):
        raise ValueError(f"stamps must be 'header' or 'bag', got {stamps!r}.")
    if emg_layout not in ("sample", "block"):
        raise ValueError(f"emg_layout must be 'sample' or 'block', got {emg_layout!r}.")
    if emg_layout == "block" and emg_fs is None:
        raise ValueError("emg_layout='block' needs emg_fs (Hz), the rate inside a block.")
    if emg_block_stamp not in ("first", "last"):
        raise ValueError(f"emg_block_stamp must be 'first' or 'last', got {emg_block_stamp!r}.")
    unknown = [r for r in topics if r not in _MSGTYPES]
    if unknown:
        raise ValueError(f"unknown role(s) {unknown} in topics; expected some of {list(_MSGTYPES)}.")
    if len(set(topics.values())) != len(topics):
        raise ValueError(f"each role needs its own topic, got {topics}.")
    if clock is not None and (clock not in topics or clock == "events"):
        raise ValueError(f"clock {clock!r} is not among the requested stream roles {list(topics)}.")
    role_of = {topic: role for role, topic in topics.items()}
    corr: dict[str, float] = {}
    for k, d in (offsets or {}).items():
        role = k if k in topics else role_of.get(k)
        if role is None:
            raise ValueError(f"offsets: {k!r} is neither a requested role nor topic ({topics}).")
        if not isinstance(d, (int, float)) or not math.isfinite(d):
            raise ValueError(f"offsets[{k!r}] must be a finite number of seconds, got {d!r}.")
        corr[role] = float(d)
    notes = []
    reader = _open_bag(path, topics)
    try:
        available = {c.topic: _norm_type(c.msgtype) for c in reader.connections}
        conns = {}
        for role, topic in topics.items():
            if topic not in available:
                listing = ", ".join(f"{t} ({m})" for t, m in sorted(available.items()))
                raise ValueError(f"{path}: topic {topic!r} (for {role}, expected "
                                 f"{' or '.join(_MSGTYPES[role])}) is not in the bag; available: {listing}.")
            if available[topic] not in _MSGTYPES[role]:
                raise TypeError(f"{path}: topic {topic!r} has type {available[topic]}, but {role} needs "
                                f"{' or '.join(_MSGTYPES[role])}.")
            conns[role] = [c for c in reader.connections if c.topic == topic]
        raw: dict[str, dict] = {r: {"bag": [], "head": [], "v": [], "extra": [], "names": None} for r in topics}
        allc = [c for cs in conns.values() for c in cs]
        current = None
        try:
            for conn, tbag, data in reader.messages(connections=allc):
                current = conn.topic
                role = role_of[conn.topic]
                msg = reader.deserialize(data, conn.msgtype)
                d = raw[role]
                d["bag"].append(tbag)
                if role == "emg":
                    arr = np.asarray(msg.data, np.float64)
                    if emg_layout == "sample":
                        d["v"].append(arr)
                    else:
                        dims = list(msg.layout.dim)
                        nch = emg_channels or (int(dims[1].size) if len(dims) >= 2 else None)
                        if nch is None:
                            raise ValueError(f"{path}: sEMG block on {topics['emg']!r} has no layout.dim[1]; "
                                             f"pass emg_channels.")
                        if arr.size % nch:
                            raise ValueError(f"{path}: sEMG block of {arr.size} values is not a multiple of "
                                             f"{nch} channels.")
                        d["v"].append(arr.reshape(-1, nch))
                    continue
                st = msg.header.stamp
                d["head"].append(int(st.sec) * 1_000_000_000 + int(st.nanosec))
                if role == "force":
                    f, m = msg.wrench.force, msg.wrench.torque
                    d["v"].append((f.x, f.y, f.z))
                    d["extra"].append((m.x, m.y, m.z))
                elif role == "position":
                    p, q = msg.pose.position, msg.pose.orientation
                    d["v"].append((p.x, p.y, p.z))
                    d["extra"].append((q.x, q.y, q.z, q.w))
                elif role in ("command", "events"):
                    v = msg.vector
                    d["v"].append((v.x, v.y, v.z))
                else:
                    names = list(msg.name)
                    if d["names"] is None:
                        d["names"] = names
                    pos = np.asarray(msg.position, np.float64)
                    if names and names != d["names"]:
                        idx = {n: i for i, n in enumerate(names)}
                        if set(idx) != set(d["names"]):
                            raise ValueError(f"{path}: joint names on {topics[role]!r} change between messages "
                                             f"({d['names']} vs {names}).")
                        pos = pos[[idx[n] for n in d["names"]]]
                    d["v"].append(pos)
        except (ValueError, TypeError):
            raise
        except Exception as err:  # a cut-off or corrupt record: struct, sqlite3, mcap, rosbags errors
            got = {r: len(d["bag"]) for r, d in raw.items()}
            raise ValueError(f"{path}: the bag is truncated or corrupt: reading topic {current!r} failed after "
                             f"{got} messages per role ({type(err).__name__}: {err}).") from err
        for role, cs in conns.items():
            listed = sum(int(c.msgcount) for c in cs)
            if listed and len(raw[role]["bag"]) < listed:
                raise ValueError(f"{path}: the bag is truncated: topic {topics[role]!r} (for {role}) lists "
                                 f"{listed} messages in its index but only {len(raw[role]['bag'])} could be read.")
    finally:
        reader.close()
    streams: dict[str, _Stream] = {}
    ns, kinds = {}, {}
    for role, d in raw.items():
        topic = topics[role]
        if not d["bag"]:
            raise ValueError(f"{path}: topic {topic!r} (for {role}, {available[topic]}) has no messages.")
        ns[role], kinds[role] = np.asarray(d["bag"], np.int64), "bag"
        if role != "emg" and stamps == "header":
            th = np.asarray(d["head"], np.int64)
            if np.all(th == 0):
                notes.append(f"{role} ({topic}): all header stamps are zero; used bag receive times.")
            else:
                ns[role], kinds[role] = th, "header"
    # Integer ns relative to the earliest stamp before going to float: epoch seconds in float64
    # resolve only ~0.2 us, which would bias the estimated rates.
    base = min(int(x.min()) for x in ns.values())
    events = None
    for role, d in raw.items():
        topic, kind = topics[role], kinds[role]
        tbag = ns[role] - base
        if role == "events":
            v = np.asarray(d["v"], np.float64)
            mag = np.abs(v)
            if np.any(mag.max(axis=1) == 0) or not np.all(np.isfinite(v)):
                i = int(np.argmax((mag.max(axis=1) == 0) | ~np.all(np.isfinite(v), axis=1)))
                raise ValueError(f"{path}: event message {i} on {topic!r} has no direction (vector "
                                 f"{v[i].tolist()}); expected the signed perturbation direction.")
            axis = np.argmax(mag, axis=1)
            sign = np.sign(v[np.arange(v.shape[0]), axis]).astype(np.int32)
            te = tbag.astype(np.float64) * 1e-9 - corr.get(role, 0.0)
            order = np.argsort(te, kind="stable")
            events = (te[order], axis[order], sign[order], topic)
            continue
        if role not in ("emg", "joint_angles"):
            v = np.asarray(d["v"], np.float64)
        elif role == "joint_angles":
            lens = {len(x) for x in d["v"]}
            if len(lens) != 1:
                raise ValueError(f"{path}: JointState messages on {topic!r} have varying lengths {sorted(lens)}.")
            v = np.asarray(d["v"], np.float64)
            if v.shape[1] == 0:
                raise ValueError(f"{path}: JointState messages on {topic!r} carry no positions.")
        else:
            if emg_layout == "sample":
                lens = {len(x) for x in d["v"]}
                if len(lens) != 1:
                    raise ValueError(f"{path}: sEMG messages on {topic!r} have varying channel counts "
                                     f"{sorted(lens)}; for blocks pass emg_layout='block'.")
                v = np.asarray(d["v"], np.float64)
            else:
                per = [len(x) for x in d["v"]]
                v = np.concatenate(d["v"], axis=0)
                # Per-sample stamps: block k's stamp marks its first or last sample.
                offs = np.concatenate([np.arange(m) - ((m - 1) if emg_block_stamp == "last" else 0)
                                       for m in per])
                tb = np.repeat(tbag.astype(np.float64) * 1e-9, per) + offs / float(emg_fs)
        t = tb if (role == "emg" and emg_layout == "block") else tbag.astype(np.float64) * 1e-9
        chans = list(raw[role]["names"] or []) if role == "joint_angles" else (
            ["x", "y", "z"] if role in ("force", "position", "command") else [f"emg{i + 1}" for i in range(v.shape[1])])
        streams[role] = _Stream(StreamInfo(name=role, source=topic, msgtype=available[topic], stamps=kind,
                                           channels=chans), t, v)
        if role == "force":
            streams["torque"] = _Stream(StreamInfo(name="torque", source=topic, msgtype=available[topic],
                                                   stamps=kind, channels=["mx", "my", "mz"]),
                                        t, np.asarray(d["extra"], np.float64))
        elif role == "position":
            streams["orientation"] = _Stream(StreamInfo(name="orientation", source=topic,
                                                        msgtype=available[topic], stamps=kind,
                                                        channels=["qx", "qy", "qz", "qw"]),
                                             t, np.asarray(d["extra"], np.float64))
    extra_of = {"force": "torque", "position": "orientation"}
    stream_offsets = {}
    for role, d in corr.items():
        if role == "events":
            continue
        stream_offsets[role] = d
        if role in extra_of:
            stream_offsets[extra_of[role]] = d
    return _assemble(streams, source=str(path), clock=clock, fs=fs, emg_clock=emg_clock, emg_fs=emg_fs,
                     gap_factor=gap_factor, on_nan=on_nan, missing=missing, align=align, notes=notes,
                     t_base=base * 1e-9, offsets=stream_offsets, events=events, protocol=protocol)
