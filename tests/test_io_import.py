"""jaxskill.io importers: ROS 1/2 bags, C3D and CSV exports onto one clock, with the irregularities reported."""

from __future__ import annotations

import numpy as np
import pytest

from jaxskill import io
from jaxskill.io import from_c3d, from_csv, from_rosbag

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
    with pytest.raises(ValueError, match=r"'Fq' \(for force\) not found; available columns: \['Time \[ms\]'"):
        from_csv(path, {**COLS, "force": ["Fx", "Fy", "Fq"]}, units=UNITS)
    with pytest.raises(ValueError, match="known length units"):
        from_csv(path, COLS, units={**UNITS, "position": "inch"})
    with pytest.raises(ValueError, match="no 'time' column"):
        from_csv(path, {k: v for k, v in COLS.items() if k != "time"})


def test_c3d_without_analog_channels(tmp_path):
    import ezc3d

    c = ezc3d.c3d()
    pts = np.zeros((4, 1, 50))
    pts[:3, 0, :] = f_pos(np.arange(50) / 100.0).T * 1000.0
    pts[3] = 1.0
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("hand",)
    c["data"]["points"] = pts
    path = tmp_path / "markers_only.c3d"
    c.write(str(path))
    with pytest.raises(ValueError, match=r"markers_only.c3d: the file has no analog channels.*force expects analog "
                                         r"channel\(s\) \['Fx', 'Fy', 'Fz'\]"):
        from_c3d(path, force=["Fx", "Fy", "Fz"])
    with pytest.raises(ValueError, match="markers_only.c3d: no source for required field.*force"):
        from_c3d(path)
    rec, rep = from_c3d(path, missing="nan")  # the markers alone still import
    np.testing.assert_allclose(np.asarray(rec.position), f_pos(np.asarray(rec.time, np.float64)), atol=1e-5)


def test_csv_unknown_column_names_file_stream_and_columns(tmp_path):
    path = write_csv(tmp_path / "export.csv")
    with pytest.raises(ValueError, match=r"export.csv: column 'EMG 9' \(for emg\) not found; available columns: "
                                         r"\['Time \[ms\]', 'Fx'"):
        from_csv(path, {**COLS, "emg": ["EMG 1 (mV)", "EMG 9"]}, units=UNITS)
    with pytest.raises(ValueError, match=r"column 'Zeit' \(for time\) not found"):
        from_csv(path, {**COLS, "time": "Zeit"}, units=UNITS)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_truncated_bags(tmp_path, storage):
    import jax.numpy as jnp

    from jaxskill.io import to_rosbag

    t = np.arange(2000) / 1000.0
    rec = io.Recording(time=jnp.asarray(t), position=jnp.asarray(f_pos(t)), force=jnp.asarray(f_force(t)), fs=1000.0)
    for frac in (0.5, 0.999):  # cut in the middle and just before the end (index / footer lost)
        path = to_rosbag(rec, tmp_path / f"{storage}_{frac}", storage=storage,
                         rates={"force": 1000.0, "position": 240.0})
        data = next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        data.write_bytes(data.read_bytes()[: int(data.stat().st_size * frac)])
        with pytest.raises(ValueError, match=rf"{path.name}: .*(truncated|corrupt)"):
            from_rosbag(path, {"force": "/ft/wrench", "position": "/tool/pose"})
    whole = bytes(write_bag(tmp_path / "r1.bag", ros1=True).read_bytes())
    cut = tmp_path / "cut.bag"
    cut.write_bytes(whole[: len(whole) * 9 // 10])
    with pytest.raises(ValueError, match=r"cut.bag: not a readable ROS 1 or ROS 2 bag -- truncated or corrupt.*"
                                         r"wanted \{'force': '/ft'"):
        from_rosbag(cut, TOPICS)


def test_missing_topic_names_file_role_and_type(bag2):
    with pytest.raises(ValueError, match=r"trial: topic '/joint_state' \(for joint_angles, expected "
                                         r"sensor_msgs/msg/JointState\) is not in the bag; available: /emg"):
        from_rosbag(bag2, {**TOPICS, "joint_angles": "/joint_state"})
    with pytest.raises(ValueError, match="offsets: '/nope' is neither a requested role nor topic"):
        from_rosbag(bag2, TOPICS, offsets={"/nope": 0.1})


def test_offsets_correct_a_known_device_clock(bag2):
    """A device whose clock runs 50 ms ahead: subtracting it moves its samples back onto the others'
    clock (``f_force`` evaluated 50 ms later), and the report records the correction."""
    rec, rep = from_rosbag(bag2, {"force": "/ft", "position": "/pose"}, clock="position", offsets={"/ft": 0.050})
    assert rep.streams["force"].correction == 0.050 and rep.streams["torque"].correction == 0.050
    assert rep.streams["force"].offset == pytest.approx(0.0, abs=1e-6)  # first stamps now agree
    assert rep.t0 == pytest.approx(T0, abs=1e-6)
    t = np.asarray(rec.time, np.float64)
    np.testing.assert_allclose(np.asarray(rec.force), f_force(t + 0.050), atol=2e-4)
    np.testing.assert_allclose(np.asarray(rec.position)[~rep.gap_mask(rec.time)],
                               f_pos(t)[~rep.gap_mask(rec.time)], atol=2e-4)
    assert "clock corrected by -0.050000 s" in rep.summary()


def test_events_file_and_with_events(tmp_path, bag2):
    from jaxskill.io import read_events, with_events

    rec, rep = from_rosbag(bag2, {"force": "/ft", "position": "/pose"}, clock="position")
    ev = tmp_path / "events.csv"
    # onsets on the bag clock (epoch s); one before the recording
    ev.write_text("onset [s],axis,sign\n"
                  f"{T0 + 0.01:.6f},X,1\n{T0 + 0.30:.6f},Z,-1\n{T0 + 0.70:.6f},1,1\n")
    t, a, s = read_events(ev)
    np.testing.assert_array_equal(a, [0, 2, 1])
    out = with_events(rec, rep, t, a, s, source=str(ev), protocol="pulses")
    assert out.protocol == "pulses"
    np.testing.assert_allclose(np.asarray(out.event_time), [0.25, 0.65], atol=1e-5)  # relative to t0 = T0 + 0.05
    np.testing.assert_array_equal(np.asarray(out.event_axis), [2, 1])
    np.testing.assert_array_equal(np.asarray(out.event_sign), [-1, 1])
    assert rep.events["n"] == 2 and rep.events["dropped"] == [pytest.approx(-0.04, abs=1e-5)]
    io.validate(out)
    bad = tmp_path / "bad.csv"
    bad.write_text("onset [s],axis,sign\n1.0,W,1\n")
    with pytest.raises(ValueError, match=r"bad.csv: event row 1"):
        read_events(bad)
    with pytest.raises(ValueError, match="none of the 1 event"):
        with_events(rec, rep, np.array([5.0]), np.array([0]), np.array([1]))


# --------------------------------------------------------------------------- a synthetic experiment as a bag

RATES = {"force": 1000.0, "position": 240.0, "joint_angles": 200.0, "emg": 2000.0, "command": 200.0}


def _experiment(protocol, duration, fs, seed=0):
    import jax
    import jax.numpy as jnp

    from jaxskill.synth import human, perturb, trials

    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    if protocol == "sin2":
        sched = perturb.sin2_schedule(k1, duration, fs)
    else:
        sched = perturb.force_pulse_schedule(k1, duration, fs, lead_in=0.5, jitter=0.5)
    rec = trials.simulate_perturbation_trial(k2, human.default_subject(), jnp.asarray(human.POSTURE_ZHANG2025), 0.3,
                                            sched, emg_fs=RATES["emg"])
    v = np.asarray(sched.valid)
    import equinox as eqx

    keep = lambda a: jnp.asarray(np.asarray(a)[v], a.dtype)  # noqa: E731  (on the host: no gather programs)
    return eqx.tree_at(lambda r: (r.event_time, r.event_axis, r.event_sign), rec,
                       (keep(rec.event_time), keep(rec.event_axis), keep(rec.event_sign)))


def _bag_vs_memory(rec, tmp, protocol, discard):
    from jaxskill import identify
    from jaxskill.io import DEFAULT_TOPICS, to_rosbag

    path = to_rosbag(rec, tmp / "experiment", rates=RATES, offsets={"emg": 0.050})
    back, rep = from_rosbag(path, DEFAULT_TOPICS, offsets={"/emg": 0.050}, protocol=protocol)
    mem = identify.identify(rec, protocol=protocol, discard=discard)
    bag = identify.identify(back, protocol=protocol, discard=discard)
    return path, back, rep, mem, bag


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    """30 s of Zhang et al.'s sin^2 perturbations: mechanics at 1 kHz (the F/T rate), sEMG synthesized at
    2 kHz on its own clock; the bag gets the pose at 240 Hz (resampled), joints and command at 200 Hz,
    F/T at 1 kHz, sEMG at 2 kHz with its device clock 50 ms ahead."""
    rec = _experiment("sin2", 30.0, 1000.0)
    return (rec,) + _bag_vs_memory(rec, tmp_path_factory.mktemp("exp"), "sin2", 2.0)


def test_synthetic_experiment_bag_gives_the_in_memory_K(experiment):
    rec, path, back, rep, mem, bag = experiment
    s = rep.streams
    for role, rate in RATES.items():
        assert s[role].fs == pytest.approx(rate, rel=1e-6), role  # each stream really has its own rate
    assert back.fs == pytest.approx(1000.0) and back.emg_fs == pytest.approx(2000.0)
    # the events topic carries the schedule: same onsets, axes, signs on the recording's clock
    np.testing.assert_allclose(np.asarray(back.event_time), np.asarray(rec.event_time), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(back.event_axis), np.asarray(rec.event_axis))
    np.testing.assert_array_equal(np.asarray(back.event_sign), np.asarray(rec.event_sign))
    np.testing.assert_array_equal(np.asarray(bag.count), np.asarray(mem.count))
    assert np.all(np.asarray(mem.count) >= 4)
    rel = np.asarray(bag.K) / np.asarray(mem.K) - 1.0
    print("K in memory", np.asarray(mem.K), "from the bag", np.asarray(bag.K), "relative", rel)
    assert np.all(np.abs(rel) < 0.01), rel
    # and both are near the truth (the identification itself works on the bag)
    np.testing.assert_allclose(np.asarray(bag.K), np.diag(np.asarray(rec.truth_K)), rtol=0.1)


def test_synthetic_experiment_emg_offset_corrected(experiment):
    rec, path, back, rep, mem, bag = experiment
    emg = np.asarray(rec.emg)
    assert rep.streams["emg"].correction == 0.050 and rep.streams["emg"].offset == pytest.approx(0.0, abs=1e-6)
    # corrected: sample j of the imported sEMG is the simulated sample j, at its true time j / 2 kHz
    n = back.emg.shape[0]
    assert n >= emg.shape[0] - 10
    np.testing.assert_allclose(np.asarray(back.emg), emg[:n], atol=1e-9)
    np.testing.assert_allclose(np.asarray(back.force), np.asarray(rec.force)[: back.force.shape[0]], atol=1e-9)
    # uncorrected: the sEMG stamps run 50 ms ahead; the report shows the offset, the common span starts
    # with the sEMG, and the force at a given time is the true one 50 ms later while the sEMG is not:
    # the sEMG lags by 100 samples.
    raw, rep_raw = from_rosbag(path, {"force": "/ft/wrench", "position": "/tool/pose", "emg": "/emg"})
    assert rep_raw.streams["emg"].offset == pytest.approx(0.050, abs=1e-6)
    assert rep_raw.t0 == pytest.approx(rep.t0 + 0.050, abs=1e-6)
    m = raw.emg.shape[0]
    np.testing.assert_allclose(np.asarray(raw.emg), emg[:m], atol=1e-9)
    np.testing.assert_allclose(np.asarray(raw.force), np.asarray(rec.force)[50: 50 + raw.force.shape[0]], atol=1e-9)
    assert np.max(np.abs(np.asarray(raw.emg) - emg[100: 100 + m])) > 1e-5


@pytest.mark.slow
def test_synthetic_pulse_experiment_at_2khz_bag_gives_the_in_memory_K(tmp_path):
    """Srivastava's force pulses, simulated at 2 kHz (the sEMG rate): every other stream is a resampled
    copy (F/T every 2nd sample, pose interpolated to 240 Hz, joints and command every 10th)."""
    rec = _experiment("pulses", 90.0, 2000.0, seed=3)  # Srivastava 2025: 18 pulses in 90 s
    _, back, rep, mem, bag = _bag_vs_memory(rec, tmp_path, "pulses", 0.0)
    assert rep.streams["force"].fs == pytest.approx(1000.0) and rec.fs == 2000.0
    np.testing.assert_array_equal(np.asarray(bag.count), np.asarray(mem.count))
    assert np.all(np.asarray(mem.count) >= 3)
    rel = np.asarray(bag.K) / np.asarray(mem.K) - 1.0
    print("pulses: K in memory", np.asarray(mem.K), "from the bag", np.asarray(bag.K), "relative", rel)
    assert np.all(np.abs(rel) < 0.01), rel


# --------------------------------------------------------------------------- ImportOptions, load, load_trajectory


@pytest.mark.parametrize("field,value,match", [
    ("on_nan", "skip", r"ImportOptions\.on_nan must be 'raise' or 'interpolate', got 'skip'"),
    ("missing", "zero", r"ImportOptions\.missing must be 'raise' or 'nan', got 'zero'"),
    ("emg_clock", "shared", r"ImportOptions\.emg_clock must be 'own' or 'main', got 'shared'"),
    ("align", "last", r"ImportOptions\.align must be 'stamps' or 'first', got 'last'"),
    ("stamps", "receive", r"ImportOptions\.stamps must be 'header' or 'bag', got 'receive'"),
    ("emg_layout", "rows", r"ImportOptions\.emg_layout must be 'sample' or 'block', got 'rows'"),
    ("emg_block_stamp", "middle", r"ImportOptions\.emg_block_stamp must be 'first' or 'last', got 'middle'"),
    ("protocol", "steps", r"ImportOptions\.protocol must be '' or 'sin2' or 'pulses', got 'steps'"),
    ("fs", float("nan"), r"ImportOptions\.fs must be a positive rate in Hz or None, got nan"),
    ("fs", -200.0, r"ImportOptions\.fs must be a positive rate in Hz or None, got -200\.0"),
    ("emg_fs", float("inf"), r"ImportOptions\.emg_fs must be a positive rate in Hz or None, got inf"),
    ("gap_factor", float("nan"), r"ImportOptions\.gap_factor must be a finite number > 1 .*got nan"),
    ("gap_factor", 1.0, r"ImportOptions\.gap_factor must be a finite number > 1 .*got 1\.0"),
    ("emg_channels", 0, r"ImportOptions\.emg_channels must be a channel count >= 1 or None, got 0"),
    ("skiprows", -1, r"ImportOptions\.skiprows must be a line count >= 0, got -1"),
    ("delimiter", ";;", r"ImportOptions\.delimiter must be one character or None, got ';;'"),
    ("force_unit", "lbf", r"ImportOptions\.force_unit must be a force unit, one of \['N', 'kN', 'mN'\], got 'lbf'"),
    ("clock", "", r"ImportOptions\.clock must be a stream name or None, got ''"),
    ("offsets", {"/emg": float("nan")}, r"ImportOptions\.offsets\['/emg'\] must be a finite number of s.*got nan"),
    ("sources", {"force": 3}, r"ImportOptions\.sources\['force'\] must be a source name or a non-empty sequence"),
    ("units", {"position": "inch"}, r"ImportOptions\.units\['position'\] must be a length unit; known length units "
                                    r"are \['m', 'cm', 'mm'\], got 'inch'"),
    ("units", {"speed": "m/s"}, r"ImportOptions\.units: unknown role 'speed'; expected some of \['time'"),
])
def test_import_options_name_the_field_the_expected_and_what_came(field, value, match):
    from conftest import raises_naming

    from jaxskill.io import ImportOptions

    with raises_naming(field, match):
        ImportOptions(**{field: value})


def test_import_options_frozen_normalized_replace():
    import dataclasses

    from jaxskill.io import ImportOptions

    o = ImportOptions(sources={"force": ["Fx", "Fy", "Fz"], "time": "t"}, offsets={"/emg": 1}, fs=100)
    assert o.sources == {"force": ("Fx", "Fy", "Fz"), "time": "t"} and o.offsets == {"/emg": 1.0}
    assert isinstance(o.fs, float) and o.fs == 100.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.fs = 200.0
    assert ImportOptions(sources={}, offsets={}, units={}) == ImportOptions()
    assert o.replace(on_nan="interpolate").on_nan == "interpolate" and o.on_nan == "raise"
    from conftest import raises_naming

    with raises_naming("on_nan", "ImportOptions.on_nan"):
        o.replace(on_nan="bridge")
    with pytest.raises(TypeError, match=r"unknown import option\(s\) \['fps'\]"):
        o.replace(fps=100.0)
    with pytest.raises(ValueError, match="emg_layout='block' needs emg_fs"):
        ImportOptions(emg_layout="block")


def test_importers_take_import_options(bag2):
    from jaxskill.io import ImportOptions, default_topics

    assert default_topics(bag2) == TOPICS  # the bag's only topic of each type
    kw, rep_kw = from_rosbag(bag2, TOPICS, clock="position", stamps="bag")
    opts = ImportOptions(clock="position", stamps="bag")
    for rec, rep in (from_rosbag(bag2, TOPICS, opts), from_rosbag(bag2, options=opts.replace(sources=TOPICS)),
                     from_rosbag(bag2, options=opts)):
        np.testing.assert_array_equal(np.asarray(rec.force), np.asarray(kw.force))
        assert rep.t0 == rep_kw.t0 and rep.streams["force"].stamps == "bag"


def _same_rec(a, b):
    for name in ("time", "position", "force", "emg", "joint_angles", "event_time"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)


def test_load_dispatches_every_format(tmp_path, bag2):
    import jax.numpy as jnp

    from jaxskill.io import ImportOptions, source_format

    t = np.arange(500) / 1000.0
    rec = io.Recording(time=jnp.asarray(t), position=jnp.asarray(f_pos(t)), force=jnp.asarray(f_force(t)), fs=1000.0)
    for p, fmt in ((io.save_npz(rec, tmp_path / "r.npz"), "npz"), (io.save_csv(rec, tmp_path / "r.csv"), "csv")):
        assert source_format(p) == fmt
        back, rep = io.load_with_report(p)
        assert rep is None
        np.testing.assert_allclose(np.asarray(back.force), np.asarray(rec.force), atol=1e-6)
        with pytest.raises(ValueError, match=rf"ImportOptions offsets apply to imported sources.*jaxskill .{fmt}"):
            io.load(p, ImportOptions(offsets={"force": 0.1}))
    # a rosbag2 directory, its .db3 file, a ROS 1 .bag
    ref, _ = from_rosbag(bag2, TOPICS, clock="position")
    opts = ImportOptions(sources=TOPICS, clock="position")
    for p in (bag2, next(bag2.glob("*.db3")), write_bag(tmp_path / "trial.bag", ros1=True)):
        assert source_format(p) == "bag"
        back, rep = io.load_with_report(p, opts)
        assert rep.fs == pytest.approx(200.0)
        np.testing.assert_allclose(np.asarray(back.force), np.asarray(ref.force), atol=1e-9)
    # C3D: force from the analog channels Fx, Fy, Fz unless the sources name others
    c3d = write_c3d(tmp_path / "t.c3d")
    assert source_format(c3d) == "c3d"
    back = io.load(c3d, ImportOptions(sources={"position": "hand", "emg": ("EMG1", "EMG2")}))
    _same_rec(back, from_c3d(c3d, marker="hand", emg=["EMG1", "EMG2"], force=["Fx", "Fy", "Fz"])[0])
    with pytest.raises(ValueError, match=r"unknown C3D role\(s\) \['joint_angles'\]"):
        io.load(c3d, ImportOptions(sources={"position": "hand", "joint_angles": "q1"}))
    # a CSV export: a .csv with sources
    exp = write_csv(tmp_path / "export.csv")
    assert source_format(exp, ImportOptions(sources=COLS)) == "csv_export"
    _same_rec(io.load(exp, ImportOptions(sources=COLS, units=UNITS, clock="force")),
              from_csv(exp, COLS, units=UNITS, clock="force")[0])
    # errors name the file
    with pytest.raises(ValueError, match=r"x.mat: unknown recording format '.mat'"):
        io.load(tmp_path / "x.mat")
    with pytest.raises(FileNotFoundError, match="none.c3d"):
        io.load(tmp_path / "none.c3d")
    with pytest.raises(FileNotFoundError, match="no_bag_here"):
        io.load(tmp_path / "no_bag_here")


def test_load_attaches_an_events_file(tmp_path, bag2):
    from jaxskill.io import ImportOptions

    ev = tmp_path / "events.csv"
    ev.write_text(f"onset [s],axis,sign\n{T0 + 0.30:.6f},Z,-1\n{T0 + 0.70:.6f},1,1\n")
    rec = io.load(bag2, ImportOptions(sources={"force": "/ft", "position": "/pose"}, clock="position",
                                      events=ev, protocol="pulses"))
    assert rec.protocol == "pulses"
    np.testing.assert_allclose(np.asarray(rec.event_time), [0.25, 0.65], atol=1e-5)
    np.testing.assert_array_equal(np.asarray(rec.event_axis), [2, 1])
    npz = io.save_npz(rec, tmp_path / "r.npz")
    with pytest.raises(ValueError, match="events: .*r.npz is a jaxskill recording with its own events"):
        io.load(npz, ImportOptions(events=ev))


def test_load_trajectory(tmp_path, bag2):
    from jaxskill.io import ImportOptions, load_trajectory

    opts = ImportOptions(sources=TOPICS, clock="position")
    tr = load_trajectory(bag2, ["position", "force"], opts)
    assert tr.y.shape == (189, 6) and tr.dt == pytest.approx(1 / 200.0) and tr.report is not None
    assert tr.channels == ["position", "force"] and tr.labels[:2] == ["position x", "position y"]
    with pytest.raises(ValueError, match="dt: .*imported onto its own clock"):
        load_trajectory(bag2, None, opts, dt=0.01)
    with pytest.raises(ValueError, match=r"missing channel\(s\) \['activation'\]; the imported recording has"):
        load_trajectory(bag2, ["activation"], opts)
    # a plain CSV (time in ms) and an .npz of arrays (dt given)
    p = tmp_path / "traj.csv"
    p.write_text("time [ms],a,b\n" + "".join(f"{10 * i},{i},{-i}\n" for i in range(20)))
    tr = load_trajectory(p, ["a", "b"])
    assert tr.dt == pytest.approx(0.01) and tr.report is None and tr.labels == ["a", "b"] and tr.y.shape == (20, 2)
    np.savez(tmp_path / "arr.npz", q=np.zeros((10, 2)))
    tr = load_trajectory(tmp_path / "arr.npz", dt=0.1)
    assert tr.channels == ["q"] and tr.labels == ["q 1", "q 2"] and tr.dt == 0.1
    with pytest.raises(ValueError, match="no time column or array; pass the sample period"):
        load_trajectory(tmp_path / "arr.npz")
