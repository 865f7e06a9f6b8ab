"""Import ROS 1 (``.bag``) and ROS 2 (rosbag2 directory, sqlite3 or mcap) recordings with ``rosbags``."""

from __future__ import annotations

from typing import cast

import numpy as np

from .clock import _assemble, _check_exists, _Stream
from .export import DEFAULT_TOPICS
from .import_report import ImportReport, StreamInfo
from .options import ImportOptions, _resolve
from .recording import Recording

__all__ = ["from_rosbag", "bag_topics", "default_topics"]

# role -> accepted message types (rosbags names both ROS 1 and ROS 2 types ``pkg/msg/Type``)
_MSGTYPES = {
    "force": ("geometry_msgs/msg/WrenchStamped",),
    "position": ("geometry_msgs/msg/PoseStamped",),
    "joint_angles": ("sensor_msgs/msg/JointState",),
    "emg": ("std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray"),
    "command": ("geometry_msgs/msg/Vector3Stamped",),
    "events": ("geometry_msgs/msg/Vector3Stamped",),
}
# the extra stream each role's messages also carry (report.extra)
_EXTRA_OF = {"force": "torque", "position": "orientation"}
_NS = 1_000_000_000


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


def default_topics(path) -> dict[str, str]:
    """Role -> topic of a bag by default: each of :data:`jaxskill.io.DEFAULT_TOPICS` (what
    :func:`jaxskill.io.to_rosbag` writes) that the bag has with the right type, else the bag's only topic
    of a role's type (force, position, joint_angles, emg). ValueError when force or position has none,
    or several candidates."""
    found = bag_topics(path)
    topics = {r: t for r, t in DEFAULT_TOPICS.items() if t in found and found[t][0] in _MSGTYPES[r]}
    for role in ("force", "position", "joint_angles", "emg"):
        if role in topics:
            continue
        cands = [t for t, (mt, _) in found.items() if mt in _MSGTYPES[role] and t not in topics.values()]
        if len(cands) == 1:
            topics[role] = cands[0]
        elif len(cands) > 1 and role in ("force", "position"):
            raise ValueError(f"{path}: several {_MSGTYPES[role][0]} topics {cands} could be the {role}; "
                             f"name one in ImportOptions.sources (CLI: --map {role}=TOPIC).")
    for role, mt in (("force", "WrenchStamped"), ("position", "PoseStamped")):
        if role not in topics:
            listing = ", ".join(f"{t} ({m})" for t, (m, _) in sorted(found.items()))
            raise ValueError(f"{path}: no {mt} topic for {role}; name it in ImportOptions.sources "
                             f"(CLI: --map {role}=TOPIC; available: {listing}).")
    return topics


def from_rosbag(path, topics: dict[str, str] | None = None, options: ImportOptions | None = None,
                **overrides) -> tuple[Recording, ImportReport]:
    """Read a ROS 1 (``.bag``) or ROS 2 (bag directory) recording with ``rosbags``' AnyReader.

    Args:
        path: a ``.bag`` file (ROS 1) or a rosbag2 directory (sqlite3 or mcap).
        topics: role -> topic, e.g. ``{"force": "/ft/wrench", "position": "/tool/pose",
            "joint_angles": "/joint_states", "emg": "/emg"}`` (default: ``options.sources``, else
            :func:`default_topics`). Message types per role:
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
        options: :class:`~jaxskill.io.ImportOptions`; ``**overrides`` replace its fields, e.g.
            ``clock="position"``, ``stamps="bag"``, ``offsets={"/emg": 0.05}`` (offsets by role or topic).
            The bag-only fields: ``stamps`` (MultiArray messages have no header, so sEMG always uses the
            receive time), ``emg_layout``, ``emg_channels``, ``emg_block_stamp`` (a block's other samples
            are spaced by ``1 / emg_fs``).

    Returns:
        ``(recording, report)``.

    Raises:
        FileNotFoundError: the path does not exist. ValueError: an unknown role, a topic not in the bag
        (the message lists the bag's topics and types), an empty stream, a truncated or corrupt bag
        (fewer messages than its index lists, or unreadable records), NaN values (unless
        ``on_nan="interpolate"``). TypeError: a topic of the wrong message type.
    """
    path = _check_exists(path)
    opts = _resolve(options, overrides)
    requested = dict(topics if topics is not None else (opts.sources or default_topics(path)))
    corr = _check_request(requested, opts)
    topics = cast(dict[str, str], requested)  # checked: one topic (a str) per role
    reader = _open_bag(path, topics)
    try:
        available, raw = _read_messages(reader, path, topics, opts)
    finally:
        reader.close()
    ns, kinds, notes = _stamps(raw, topics, available, path, opts)
    # Integer ns relative to the earliest stamp before going to float: epoch seconds in float64
    # resolve only ~0.2 us, which would bias the estimated rates.
    base = min(int(x.min()) for x in ns.values())
    streams: dict[str, _Stream] = {}
    events = None
    for role, d in raw.items():
        topic, t = topics[role], (ns[role] - base).astype(np.float64) * 1e-9
        if role == "events":
            events = _events(path, topic, d["v"], t - corr.get(role, 0.0))
            continue
        t, v = _values(path, role, topic, d, t, opts)
        msgtype, stamps = available[topic], kinds[role]
        chans = list(d["names"] or []) if role == "joint_angles" else (
            ["x", "y", "z"] if role in ("force", "position", "command") else [f"emg{i + 1}" for i in range(v.shape[1])])
        streams[role] = _Stream(StreamInfo(name=role, channels=chans, source=topic, msgtype=msgtype, stamps=stamps),
                                t, v)
        if role in _EXTRA_OF:
            name = _EXTRA_OF[role]
            chans = ["mx", "my", "mz"] if role == "force" else ["qx", "qy", "qz", "qw"]
            extra = np.asarray(d["extra"], np.float64)
            streams[name] = _Stream(StreamInfo(name=name, channels=chans, source=topic, msgtype=msgtype,
                                               stamps=stamps), t, extra)
    stream_offsets = {}
    for role, d in corr.items():
        if role != "events":
            stream_offsets[role] = d
            if role in _EXTRA_OF:
                stream_offsets[_EXTRA_OF[role]] = d
    return _assemble(streams, opts.replace(offsets=stream_offsets or None), source=str(path), notes=notes,
                     t_base=base * 1e-9, events=events)


def _check_request(topics: dict, opts: ImportOptions) -> dict[str, float]:
    """Check the role -> topic map and ``opts.clock``; return the known clock offsets by role."""
    unknown = [r for r in topics if r not in _MSGTYPES]
    if unknown:
        raise ValueError(f"unknown role(s) {unknown} in topics; expected some of {list(_MSGTYPES)}.")
    bad = {k: v for k, v in topics.items() if not isinstance(v, str)}
    if bad:
        raise ValueError(f"topics: a bag role takes one topic, got {bad}.")
    if len(set(topics.values())) != len(topics):
        raise ValueError(f"each role needs its own topic, got {topics}.")
    if opts.clock is not None and (opts.clock not in topics or opts.clock == "events"):
        raise ValueError(f"clock {opts.clock!r} is not among the requested stream roles {list(topics)}.")
    role_of = {topic: role for role, topic in topics.items()}
    corr: dict[str, float] = {}
    for k, d in (opts.offsets or {}).items():
        role = k if k in topics else role_of.get(k)
        if role is None:
            raise ValueError(f"offsets: {k!r} is neither a requested role nor topic ({topics}).")
        corr[role] = d
    return corr


def _read_messages(reader, path, topics: dict, opts: ImportOptions) -> tuple[dict, dict]:
    """``(topic -> message type, role -> raw lists)``: every message of the requested topics, decoded.
    The raw lists per role: ``bag`` receive ns, ``head`` header ns, ``v`` values, ``extra`` (torque or
    orientation), ``names`` (joint names)."""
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
    role_of = {topic: role for role, topic in topics.items()}
    raw: dict[str, dict] = {r: {"bag": [], "head": [], "v": [], "extra": [], "names": None} for r in topics}
    current = None
    try:
        for conn, tbag, data in reader.messages(connections=[c for cs in conns.values() for c in cs]):
            current = conn.topic
            role = role_of[conn.topic]
            raw[role]["bag"].append(tbag)
            _decode(raw[role], role, reader.deserialize(data, conn.msgtype), path, topics[role], opts)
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
    return available, raw


def _decode(d: dict, role: str, msg, path, topic: str, opts: ImportOptions) -> None:
    """Append one deserialized message of ``role`` to its raw lists ``d``."""
    if role == "emg":
        arr = np.asarray(msg.data, np.float64)
        if opts.emg_layout == "sample":
            d["v"].append(arr)
            return
        dims = list(msg.layout.dim)
        nch = opts.emg_channels or (int(dims[1].size) if len(dims) >= 2 else None)
        if nch is None:
            raise ValueError(f"{path}: sEMG block on {topic!r} has no layout.dim[1]; pass emg_channels.")
        if arr.size % nch:
            raise ValueError(f"{path}: sEMG block of {arr.size} values is not a multiple of {nch} channels.")
        d["v"].append(arr.reshape(-1, nch))
        return
    st = msg.header.stamp
    d["head"].append(int(st.sec) * _NS + int(st.nanosec))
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
                raise ValueError(f"{path}: joint names on {topic!r} change between messages "
                                 f"({d['names']} vs {names}).")
            pos = pos[[idx[n] for n in d["names"]]]
        d["v"].append(pos)


def _stamps(raw: dict, topics: dict, available: dict, path, opts: ImportOptions) -> tuple[dict, dict, list]:
    """``(role -> int64 epoch ns, role -> "header"/"bag", notes)``: header stamps where asked for and
    not all zero, else receive times."""
    ns, kinds, notes = {}, {}, []
    for role, d in raw.items():
        topic = topics[role]
        if not d["bag"]:
            raise ValueError(f"{path}: topic {topic!r} (for {role}, {available[topic]}) has no messages.")
        ns[role], kinds[role] = np.asarray(d["bag"], np.int64), "bag"
        if role != "emg" and opts.stamps == "header":
            th = np.asarray(d["head"], np.int64)
            if np.all(th == 0):
                notes.append(f"{role} ({topic}): all header stamps are zero; used bag receive times.")
            else:
                ns[role], kinds[role] = th, "header"
    return ns, kinds, notes


def _events(path, topic: str, vectors: list, t: np.ndarray) -> tuple:
    """``(onset s, axis, sign, topic)`` sorted by onset, from one signed direction vector per message."""
    v = np.asarray(vectors, np.float64)
    mag = np.abs(v)
    if np.any(mag.max(axis=1) == 0) or not np.all(np.isfinite(v)):
        i = int(np.argmax((mag.max(axis=1) == 0) | ~np.all(np.isfinite(v), axis=1)))
        raise ValueError(f"{path}: event message {i} on {topic!r} has no direction (vector "
                         f"{v[i].tolist()}); expected the signed perturbation direction.")
    axis = np.argmax(mag, axis=1)
    sign = np.sign(v[np.arange(v.shape[0]), axis]).astype(np.int32)
    order = np.argsort(t, kind="stable")
    return t[order], axis[order], sign[order], topic


def _values(path, role: str, topic: str, d: dict, t: np.ndarray, opts: ImportOptions):
    """``(t (N,) s, v (N, C))`` of a role's messages; sEMG blocks get one stamp per sample."""
    if role not in ("emg", "joint_angles"):
        return t, np.asarray(d["v"], np.float64)
    if role == "joint_angles":
        lens = {len(x) for x in d["v"]}
        if len(lens) != 1:
            raise ValueError(f"{path}: JointState messages on {topic!r} have varying lengths {sorted(lens)}.")
        v = np.asarray(d["v"], np.float64)
        if v.shape[1] == 0:
            raise ValueError(f"{path}: JointState messages on {topic!r} carry no positions.")
        return t, v
    if opts.emg_layout == "sample":
        lens = {len(x) for x in d["v"]}
        if len(lens) != 1:
            raise ValueError(f"{path}: sEMG messages on {topic!r} have varying channel counts "
                             f"{sorted(lens)}; for blocks pass emg_layout='block'.")
        return t, np.asarray(d["v"], np.float64)
    per = [len(x) for x in d["v"]]
    # Per-sample stamps: block k's stamp marks its first or last sample.
    offs = np.concatenate([np.arange(m) - ((m - 1) if opts.emg_block_stamp == "last" else 0) for m in per])
    assert opts.emg_fs is not None  # ImportOptions refuses emg_layout="block" without emg_fs
    return np.repeat(t, per) + offs / float(opts.emg_fs), np.concatenate(d["v"], axis=0)
