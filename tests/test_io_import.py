"""jaxskill.io_import: ROS 1/2 bags, C3D and CSV exports onto one clock, with the irregularities reported."""

from __future__ import annotations

import numpy as np
import pytest

from jaxskill import io
from jaxskill.io_import import from_c3d, from_csv, from_rosbag

T0 = 1_700_000_000.0  # bag epoch (s)
NS = 1_000_000_000


def f_force(t):
    return np.stack([np.sin(2 * np.pi * 1.0 * t), np.cos(2 * np.pi * 0.5 * t), 0.5 * t + 1.0], axis=-1)


def f_pos(t):
    return np.stack([0.1 * np.sin(2 * np.pi * 0.7 * t), 0.05 * np.cos(2 * np.pi * 0.3 * t), 0.2 + 0.01 * t], axis=-1)


def f_joint(t):
    return np.stack([0.3 * np.sin(2 * np.pi * 0.4 * t), 0.2 * t], axis=-1)


def f_emg(t):
    return np.stack([1e-3 * np.sin(2 * np.pi * 5.0 * t), 2e-4 * t], axis=-1)


# Streams (times relative to T0): F/T 1 kHz from 0.050 s (the known offset), pose 200 Hz from 0 with a
# duplicated stamp at 0.25 s and a gap (0.5, 0.6) s, joints 100 Hz with two stamps swapped, sEMG 2 kHz
# (bag receive times) from 0.02 s. Bag receive times lag the header stamps by 3 ms.
DUR = 1.0
T_FT = 0.050 + np.arange(int(0.95 * 1000)) / 1000.0
T_POSE = np.arange(int(DUR * 200)) / 200.0
T_POSE = T_POSE[(T_POSE < 0.5) | (T_POSE >= 0.6)]
T_JOINT = np.arange(int(DUR * 100)) / 100.0
T_EMG = 0.02 + np.arange(int(0.98 * 2000)) / 2000.0
LAG = 0.003


def _ns(t_rel):
    return int(T0) * NS + int(round(t_rel * NS))  # exact integer ns (epoch s in float64 round to ~0.2 us)


def _stamp(ts, t_rel):
    ns = _ns(t_rel)
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // NS, nanosec=ns % NS)


def _header(ts, t_rel, ros1):
    H = ts.types["std_msgs/msg/Header"]
    return H(seq=0, stamp=_stamp(ts, t_rel), frame_id="w") if ros1 else H(stamp=_stamp(ts, t_rel), frame_id="w")


def _messages(ts, ros1, nan_force=False):
    """(topic, msgtype, [(bag_ns, msg)]) per stream."""
    g = ts.types
    V3, Q = g["geometry_msgs/msg/Vector3"], g["geometry_msgs/msg/Quaternion"]
    out = []
    ft = []
    for i, t in enumerate(T_FT):
        f = f_force(t)
        if nan_force and i == 100:
            f = f.copy()
            f[1] = np.nan
        w = g["geometry_msgs/msg/Wrench"](force=V3(x=f[0], y=f[1], z=f[2]), torque=V3(x=t, y=0.0, z=0.0))
        ft.append((t, g["geometry_msgs/msg/WrenchStamped"](header=_header(ts, t, ros1), wrench=w)))
    out.append(("/ft", "geometry_msgs/msg/WrenchStamped", ft))
    pose = []
    for t in T_POSE:
        p = f_pos(t)
        ps = g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                         orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0))
        msg = g["geometry_msgs/msg/PoseStamped"](header=_header(ts, t, ros1), pose=ps)
        pose.append((t, msg))
        if abs(t - 0.25) < 1e-9:  # the same stamp again, received 1 ms later
            pose.append((t + 0.001, msg))
    out.append(("/pose", "geometry_msgs/msg/PoseStamped", pose))
    js = []
    order = list(range(len(T_JOINT)))
    order[30], order[31] = 31, 30  # two stamps arrive out of order
    for k in order:
        t = T_JOINT[k]
        msg = g["sensor_msgs/msg/JointState"](header=_header(ts, t, ros1), name=["j1", "j2"],
                                              position=f_joint(t), velocity=np.zeros(0), effort=np.zeros(0))
        js.append((T_JOINT[len(js)], msg))
    out.append(("/joints", "sensor_msgs/msg/JointState", js))
    layout = g["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    emg = [(t - LAG, g["std_msgs/msg/Float32MultiArray"](layout=layout, data=f_emg(t).astype(np.float32)))
           for t in T_EMG]
    out.append(("/emg", "std_msgs/msg/Float32MultiArray", emg))
    return out


def write_bag(path, ros1=False, nan_force=False, empty_topic=False):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer

        writer, ser = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        writer, ser = Writer(path, version=8), ts.serialize_cdr
    with writer:
        for topic, mt, msgs in _messages(ts, ros1, nan_force):
            conn = writer.add_connection(topic, mt, typestore=ts)
            for t, msg in msgs:
                writer.write(conn, _ns(t + LAG), ser(msg, mt))
        if empty_topic:
            writer.add_connection("/empty", "geometry_msgs/msg/WrenchStamped", typestore=ts)
    return path


TOPICS = {"force": "/ft", "position": "/pose", "joint_angles": "/joints", "emg": "/emg"}


@pytest.fixture(scope="module")
def bag2(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("b2") / "trial")


def _check_bag(rec, rep):
    assert rep.fs == pytest.approx(200.0) and rec.fs == pytest.approx(200.0)
    start = 0.050  # the latest first stamp (F/T); the end is the earliest last stamp (joints, 0.99 s)
    assert rep.t0 == pytest.approx(T0 + start, abs=1e-6)
    t = np.asarray(rec.time, np.float64) + start
    assert t[-1] == pytest.approx(0.99, abs=1e-6) and rec.time.shape == (189,)
    ok = ~rep.gap_mask(rec.time)
    assert (~ok).sum() > 10  # the pose gap is masked
    np.testing.assert_allclose(np.asarray(rec.force), f_force(t), atol=2e-4)
    np.testing.assert_allclose(np.asarray(rec.position)[ok], f_pos(t)[ok], atol=2e-4)
    np.testing.assert_allclose(np.asarray(rec.joint_angles), f_joint(t), atol=2e-3)
    assert rec.emg_fs == pytest.approx(2000.0, rel=1e-6)
    te = np.asarray(rec.emg_time, np.float64) + start
    np.testing.assert_allclose(np.asarray(rec.emg), f_emg(te), atol=2e-5)
    np.testing.assert_allclose(rep.extra["torque"][:, 0], t, atol=1e-6)
    s = rep.streams
    # offsets: first stamps relative to the clock stream (pose, from 0 s)
    assert s["force"].offset == pytest.approx(0.050, abs=1e-6)
    assert s["joint_angles"].offset == pytest.approx(0.0, abs=1e-6)
    assert s["emg"].offset == pytest.approx(0.020, abs=1e-6)  # bag times (MultiArray has no header)
    assert s["emg"].stamps == "bag" and s["force"].stamps == "header"
    assert s["position"].duplicates == [pytest.approx(0.25 - start, abs=1e-6)]
    assert len(s["position"].gaps) == 1
    a, b = s["position"].gaps[0]
    assert a == pytest.approx(0.495 - start, abs=1e-6) and b == pytest.approx(0.6 - start, abs=1e-6)
    assert s["joint_angles"].nonmonotonic == [31]
    assert s["joint_angles"].channels == ["j1", "j2"]
    assert not s["force"].gaps and not s["force"].duplicates
    assert not rep.clean
    assert "1 duplicate" in rep.summary()
    io.validate(rec)


def test_rosbag2_resampled_and_reported(bag2):
    rec, rep = from_rosbag(bag2, TOPICS, clock="position")
    _check_bag(rec, rep)


def test_rosbag1(tmp_path):
    path = write_bag(tmp_path / "trial.bag", ros1=True)
    rec, rep = from_rosbag(path, TOPICS, clock="position")
    _check_bag(rec, rep)


def test_rosbag_bag_stamps_and_fs(bag2):
    rec, rep = from_rosbag(bag2, {"force": "/ft", "position": "/pose"}, stamps="bag", fs=100.0)
    assert rep.clock == "fs" and rec.fs == 100.0
    assert rep.streams["force"].stamps == "bag"
    # receive times lag the header stamps by LAG: the signals appear LAG late
    assert rep.t0 == pytest.approx(T0 + 0.050 + LAG, abs=1e-6)
    t = np.asarray(rec.time, np.float64) + 0.050
    np.testing.assert_allclose(np.asarray(rec.force), f_force(t), atol=2e-4)
    assert rec.emg is None and rec.joint_angles is None


def test_rosbag_align_first(bag2):
    rec, rep = from_rosbag(bag2, {"force": "/ft", "position": "/pose"}, clock="position", align="first")
    assert rep.streams["force"].offset == pytest.approx(0.050, abs=1e-6)  # still reported
    assert rep.t0 == pytest.approx(T0, abs=1e-6)
    t = np.asarray(rec.time, np.float64)
    np.testing.assert_allclose(np.asarray(rec.force), f_force(t + 0.050), atol=2e-4)


def test_rosbag_errors(bag2, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope"):
        from_rosbag(tmp_path / "nope", TOPICS)
    with pytest.raises(ValueError, match=r"'/wrench'.*available: /emg \(std_msgs/msg/Float32MultiArray\)"):
        from_rosbag(bag2, {"force": "/wrench", "position": "/pose"})
    with pytest.raises(TypeError, match="/pose.*PoseStamped.*WrenchStamped"):
        from_rosbag(bag2, {"force": "/pose", "position": "/ft"})
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag")
    with pytest.raises(ValueError, match="not a readable ROS"):
        from_rosbag(junk, TOPICS)
    with pytest.raises(ValueError, match="unknown role"):
        from_rosbag(bag2, {"torque": "/ft"})
    with pytest.raises(ValueError, match="required field.*position"):
        from_rosbag(bag2, {"force": "/ft"})
    rec, rep = from_rosbag(bag2, {"force": "/ft"}, missing="nan")
    assert rep.missing == ["position"] and np.all(np.isnan(np.asarray(rec.position)))
    with pytest.raises(ValueError, match="position.*non-finite"):
        io.validate(rec)
    with pytest.raises(ValueError, match="block.*emg_fs"):
        from_rosbag(bag2, TOPICS, emg_layout="block")


def test_rosbag_empty_and_nan(tmp_path):
    path = write_bag(tmp_path / "bad", nan_force=True, empty_topic=True)
    with pytest.raises(ValueError, match="'/empty'.*no messages"):
        from_rosbag(path, {"force": "/empty", "position": "/pose"})
    with pytest.raises(ValueError, match=r"force.*1 sample\(s\) with NaN.*sample 100, channel y"):
        from_rosbag(path, {"force": "/ft", "position": "/pose"})
    rec, rep = from_rosbag(path, {"force": "/ft", "position": "/pose"}, on_nan="interpolate")
    assert rep.streams["force"].nan_count == 1 and rep.streams["force"].first_nan == 100
    t = np.asarray(rec.time, np.float64) + 0.050
    np.testing.assert_allclose(np.asarray(rec.force), f_force(t), atol=1e-3)


def test_rosbag_emg_blocks(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    g = ts.types
    D = g["std_msgs/msg/MultiArrayDimension"]
    path = tmp_path / "blocks"
    efs, blk = 2000.0, 20
    te = np.arange(2000) / efs
    with Writer(path, version=8) as w:
        ce = w.add_connection("/emg", "std_msgs/msg/Float32MultiArray", typestore=ts)
        for k in range(0, te.size, blk):
            tb = te[k:k + blk]
            lay = g["std_msgs/msg/MultiArrayLayout"](dim=[D(label="samples", size=blk, stride=2 * blk),
                                                          D(label="channels", size=2, stride=2)], data_offset=0)
            m = g["std_msgs/msg/Float32MultiArray"](layout=lay, data=f_emg(tb).astype(np.float32).ravel())
            w.write(ce, _ns(tb[-1]), ts.serialize_cdr(m, "std_msgs/msg/Float32MultiArray"))
    rec, rep = from_rosbag(path, {"emg": "/emg"}, emg_layout="block", emg_fs=efs, missing="nan")
    assert rec.emg.shape[1] == 2 and rep.streams["emg"].n_samples == 2000
    assert not rep.streams["emg"].gaps and not rep.streams["emg"].duplicates
    np.testing.assert_allclose(np.asarray(rec.emg), f_emg(np.asarray(rec.emg_time, np.float64)), atol=1e-6)


# --------------------------------------------------------------------------- C3D


def write_c3d(path, nan_frame=None):
    import ezc3d

    c = ezc3d.c3d()
    nf, prate, arate = 100, 100.0, 1000.0
    tp = np.arange(nf) / prate
    ta = np.arange(nf * 10) / arate
    pts = np.zeros((4, 2, nf))
    pts[:3, 0, :] = f_pos(tp).T * 1000.0  # mm
    pts[:3, 1, :] = 2 * f_pos(tp).T * 1000.0
    pts[3] = 1.0
    if nan_frame is not None:
        pts[:3, 0, nan_frame] = np.nan
    c["parameters"]["POINT"]["RATE"]["value"] = [prate]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("hand", "elbow")
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c["data"]["points"] = pts
    ana = np.concatenate([f_emg(ta).T, f_force(ta).T], axis=0)[None]
    c["parameters"]["ANALOG"]["RATE"]["value"] = [arate]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ("EMG1", "EMG2", "Fx", "Fy", "Fz")
    c["parameters"]["ANALOG"]["UNITS"]["value"] = ["V", "V", "N", "N", "N"]
    c["data"]["analogs"] = ana
    c.write(str(path))
    return path


def test_c3d_roundtrip(tmp_path):
    path = write_c3d(tmp_path / "t.c3d")
    rec, rep = from_c3d(path, marker="hand", emg=["EMG1", "EMG2"], force=["Fx", "Fy", "Fz"])
    assert rec.fs == pytest.approx(100.0) and rec.emg_fs == pytest.approx(1000.0)
    t = np.asarray(rec.time, np.float64)
    assert t.size == 100
    np.testing.assert_allclose(np.asarray(rec.position), f_pos(t), atol=1e-5)
    np.testing.assert_allclose(rep.extra["elbow"], 2 * f_pos(t), atol=1e-5)
    np.testing.assert_allclose(np.asarray(rec.force), f_force(t), atol=1e-4)
    np.testing.assert_allclose(np.asarray(rec.emg), f_emg(np.asarray(rec.emg_time, np.float64)), atol=1e-6)
    assert rep.clean
    io.validate(rec)


def test_c3d_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.c3d"):
        from_c3d(tmp_path / "missing.c3d")
    path = write_c3d(tmp_path / "t.c3d", nan_frame=40)
    with pytest.raises(ValueError, match=r"markers \['hand', 'elbow'\]"):
        from_c3d(path, force=["Fx", "Fy", "Fz"])
    with pytest.raises(ValueError, match=r"'wrist' not found.*\['hand', 'elbow'\]"):
        from_c3d(path, marker="wrist", force=["Fx", "Fy", "Fz"])
    with pytest.raises(ValueError, match=r"\['EMG9'\].*available analog channels: \['EMG1'"):
        from_c3d(path, marker="elbow", emg=["EMG9"], force=["Fx", "Fy", "Fz"])
    with pytest.raises(ValueError, match="position.*NaN.*sample 40"):
        from_c3d(path, marker="hand", force=["Fx", "Fy", "Fz"])
    rec, rep = from_c3d(path, marker="elbow", force=["Fx", "Fy", "Fz"])  # an occluded extra marker is fine
    assert rep.streams["hand"].nan_count == 1 and np.all(np.isfinite(rep.extra["hand"]))
    rec, rep = from_c3d(path, marker="hand", force=["Fx", "Fy", "Fz"], on_nan="interpolate")
    assert rep.streams["position"].nan_count == 1
    np.testing.assert_allclose(np.asarray(rec.position), f_pos(np.asarray(rec.time, np.float64)), atol=1e-3)


# --------------------------------------------------------------------------- CSV


def write_csv(path, delim=";"):
    """An interleaved export: 1 kHz EMG rows, F/T and mocap (mm) every 10th row, time in ms."""
    t = np.arange(1000) / 1000.0
    lines = [delim.join(["Time [ms]", "Fx", "Fy", "Fz", "X (mm)", "Y (mm)", "Z (mm)", "EMG 1 (mV)", "EMG 2 (mV)"])]
    for i, ti in enumerate(t):
        e = f_emg(ti) * 1e3
        if i % 10 == 0:
            f, p = f_force(ti), f_pos(ti) * 1e3
            cells = [f"{v:.9g}" for v in (*f, *p)]
        else:
            cells = [""] * 6
        lines.append(delim.join([f"{ti * 1e3:.6f}", *cells, f"{e[0]:.9g}", f"{e[1]:.9g}"]))
    path.write_text("\n".join(lines) + "\n")
    return path


COLS = {"time": "Time [ms]", "force": ["Fx", "Fy", "Fz"], "position": ["X (mm)", "Y (mm)", "Z (mm)"],
        "emg": ["EMG 1 (mV)", "EMG 2 (mV)"]}
UNITS = {"time": "ms", "position": "mm", "emg": "mV"}


def test_csv_column_map(tmp_path):
    path = write_csv(tmp_path / "export.csv")
    rec, rep = from_csv(path, COLS, units=UNITS, clock="force")
    assert rec.fs == pytest.approx(100.0) and rec.emg_fs == pytest.approx(1000.0)
    t = np.asarray(rec.time, np.float64)
    np.testing.assert_allclose(np.asarray(rec.force), f_force(t), atol=1e-5)
    np.testing.assert_allclose(np.asarray(rec.position), f_pos(t), atol=1e-6)
    np.testing.assert_allclose(np.asarray(rec.emg), f_emg(np.asarray(rec.emg_time, np.float64)), atol=1e-8)
    assert rep.clean
    main, _ = from_csv(path, COLS, units=UNITS, clock="force", emg_clock="main")
    assert main.emg_time is None and main.emg.shape == (t.size, 2)
    np.testing.assert_allclose(np.asarray(main.emg), f_emg(t), atol=1e-8)
    # and it saves through jaxskill.io like any recording
    io.save_npz(rec, tmp_path / "r.npz")
    back = io.load_npz(tmp_path / "r.npz")
    np.testing.assert_allclose(np.asarray(back.force), np.asarray(rec.force), atol=1e-6)


def test_csv_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="none.csv"):
        from_csv(tmp_path / "none.csv", COLS)
    path = write_csv(tmp_path / "export.csv")
    with pytest.raises(ValueError, match=r"'Fq' not found; available columns: \['Time \[ms\]'"):
        from_csv(path, {**COLS, "force": ["Fx", "Fy", "Fq"]}, units=UNITS)
    with pytest.raises(ValueError, match="known length units"):
        from_csv(path, COLS, units={**UNITS, "position": "inch"})
    with pytest.raises(ValueError, match="no 'time' column"):
        from_csv(path, {k: v for k, v in COLS.items() if k != "time"})
