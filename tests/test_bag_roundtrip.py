"""Issue 16 round trips: a simulated run recorded as a ROS 2 bag and replayed open loop gives the live
run's map and gaze decisions; so does the same bag re-written by an independent writer (mcap-ros2-support),
a rosbag2 folder, and the bag as another robot head would have written it (other topic and joint names,
joint signs, BGR images, a 4-channel audio layout, an IMU in a REP 103 frame) read through its own topics file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import record_sim, small_config, transcode_with_mcap_ros2

from bvm.bags import ReplayConfig, load_topics, read_bag, replay_bag
from bvm.bags.messages import MSG
from bvm.bags.topics import default_topics_path
from bvm.experiment import run_experiment
from bvm.map import BVM

#: float32 tolerance on the filter's state (probabilities).
STATE_ATOL = 1e-6


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("rec")
    cfg = small_config(2.0)
    live = record_sim(root / "live", root / "run.mcap", cfg)
    return {"root": root, "cfg": cfg, "live": live, "bag": root / "run.mcap",
            "topics": load_topics(default_topics_path())}


def _same_run(live, rep, live_map: Path, rep_map: Path) -> None:
    a, b = BVM.load(live_map).state, BVM.load(rep_map).state
    assert a.shape == b.shape
    np.testing.assert_allclose(b, a, rtol=0, atol=STATE_ATOL)
    assert len(rep.diagnostics) == len(live.diagnostics)
    for d1, d2 in zip(live.diagnostics, rep.diagnostics):
        assert (d2.gaze, d2.gaze_source, d2.sensors, d2.n_readings) == (d1.gaze, d1.gaze_source, d1.sensors,
                                                                        d1.n_readings), f"step {d1.step}"


def test_replay_gives_the_live_map_and_gaze_decisions(recorded: dict, tmp_path: Path) -> None:
    rep = replay_bag(recorded["bag"], recorded["topics"], tmp_path / "rep", figures=False)
    live = recorded["live"]
    _same_run(live, rep, live.out_dir / "map.h5", rep.out_dir / "map.h5")
    g = rep.metrics["gaze"]
    assert g["recorded_commands"] == g["commands_sent"] > 0
    assert g["agreement"] == 1.0
    # the map moved away from the prior (the comparison is not between two empty maps)
    assert np.abs(BVM.load(rep.out_dir / "map.h5").occupancy - 0.5).max() > 0.2
    rows = (tmp_path / "rep" / "gaze.csv").read_text().splitlines()
    assert len(rows) == 1 + len(live.diagnostics)


def test_recording_leaves_the_run_unchanged(recorded: dict, tmp_path: Path) -> None:
    plain = run_experiment(recorded["cfg"], tmp_path / "plain", figures=False)
    np.testing.assert_array_equal(BVM.load(plain.out_dir / "map.h5").state,
                                  BVM.load(recorded["live"].out_dir / "map.h5").state)
    assert [d.gaze for d in plain.diagnostics] == [d.gaze for d in recorded["live"].diagnostics]


def test_bag_holds_what_the_run_sensed(recorded: dict) -> None:
    s = read_bag(recorded["bag"], recorded["topics"])
    cfg, live = recorded["cfg"], recorded["live"]
    n_vision = sum(dict(d.n_readings)["vision"] for d in live.diagnostics)
    assert s.stereo is not None and s.stereo.t.size == n_vision
    assert s.stereo.left[0].shape == (48, 64, 3)
    last_step_s = (len(live.diagnostics) - 1) / cfg.rate_hz
    assert s.imu is not None and s.imu.t.size == int(round(last_step_s * 100)) + 1  # 100 Hz from t = 0
    assert s.audio is not None and s.audio.present.all()
    # the ear stream covers the run up to its last step
    assert s.audio.samples.shape[1] == int(round(last_step_s * s.audio.fs_hz))
    assert s.commands is not None and s.commands.t.size == sum(d.gaze_source != "none" for d in live.diagnostics)
    rc = s.run_config
    assert rc is not None and rc["experiment"]["grid"] == cfg.grid.to_dict()
    assert s.stereo.camera.baseline_m == pytest.approx(rc["sim"]["camera"]["baseline_m"])


def test_independent_writer_replays_the_same(recorded: dict, tmp_path: Path) -> None:
    """The bag re-encoded by mcap-ros2-support (not rosbags) replays to the same map and gaze."""
    other = tmp_path / "other.mcap"
    assert transcode_with_mcap_ros2(recorded["bag"], other) > 100
    rep = replay_bag(other, recorded["topics"], tmp_path / "rep", figures=False)
    live = recorded["live"]
    _same_run(live, rep, live.out_dir / "map.h5", rep.out_dir / "map.h5")


def test_our_bag_decodes_with_mcap_ros2(recorded: dict) -> None:
    """The reverse direction: mcap-ros2-support's own decoder reads our messages with the same values."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    s = read_bag(recorded["bag"], recorded["topics"])
    seen = set()
    with recorded["bag"].open("rb") as fh:
        for schema, channel, message, ros in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/stereo/left/image_raw" and "image" not in seen:
                img = np.frombuffer(ros.data, np.uint8).reshape(ros.height, ros.width, 3)
                np.testing.assert_array_equal(img, s.stereo.left[0])
                seen.add("image")
            elif channel.topic == "/joint_states" and "joints" not in seen:
                assert list(ros.name) == ["pan", "tilt"]
                assert ros.position[0] == s.joints.pan[0]
                seen.add("joints")
            elif channel.topic == "/audio/audio_info":
                assert (ros.channels, ros.sample_rate, ros.sample_format) == (2, s.audio.fs_hz, "F64LE")
                seen.add("info")
    assert seen == {"image", "joints", "info"}


def test_rosbag2_folder_recording_replays(tmp_path: Path) -> None:
    """``--record DIR`` (no .mcap suffix): a rosbag2 folder (metadata.yaml + MCAP storage) by rosbags."""
    cfg = small_config(1.5, seed=3, modality="vision")
    live = record_sim(tmp_path / "live", tmp_path / "bagdir", cfg)
    assert (tmp_path / "bagdir" / "metadata.yaml").is_file()
    rep = replay_bag(tmp_path / "bagdir", load_topics(default_topics_path()), tmp_path / "rep", figures=False)
    _same_run(live, rep, live.out_dir / "map.h5", rep.out_dir / "map.h5")


# ------------------------------------------------------------------ another robot's bag
#: REP 103 IMU frame (x forward, y left, z up) into bvm's head frame (X right, Y down, Z forward).
R_HEAD_IMU_REP103 = ((0.0, -1.0, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0))


def _foreign(topic: str, msgtype: str, msg: dict) -> list[tuple[str, str, dict]]:
    """The simulator's messages as a different head publishes them."""
    R = np.array(R_HEAD_IMU_REP103)
    if msgtype == MSG["joint_state"]:
        pan, tilt = msg["position"][:2]
        msg = dict(msg, name=["neck_roll", "head_tilt_joint", "head_pan_joint"], position=[0.3, tilt, -pan],
                   velocity=[])
        return [({"/joint_states": "/head/joint_states", "/head/command": "/head/goal"}[topic], msgtype, msg)]
    if msgtype == MSG["image"]:
        img = np.frombuffer(msg["data"], np.uint8).reshape(msg["height"], msg["width"], 3)
        msg = dict(msg, encoding="bgr8", data=np.ascontiguousarray(img[:, :, ::-1]).tobytes())
        return [(topic.replace("/stereo/", "/cam/"), msgtype, msg)]
    if msgtype == MSG["camera_info"]:
        return [(topic.replace("/stereo/", "/cam/"), msgtype, msg)]
    if msgtype == MSG["imu"]:
        for key in ("angular_velocity", "linear_acceleration"):
            v = np.array([msg[key][c] for c in "xyz"])
            x, y, z = R.T @ v  # into the IMU's own frame
            msg = dict(msg, **{key: {"x": x, "y": y, "z": z}})
        return [("/imu/raw", msgtype, msg)]
    if msgtype == MSG["audio"]:
        x = np.frombuffer(msg["audio"]["data"], "<f8").reshape(-1, 2)
        four = np.column_stack([np.full(len(x), 0.01), x[:, 1], np.zeros(len(x)), x[:, 0]])
        return [("/mic/audio", msgtype, dict(msg, audio={"data": four.astype("<f8").tobytes()}))]
    if msgtype == MSG["audio_info"]:
        return [("/mic/info", msgtype, dict(msg, channels=4))]
    return [(topic, msgtype, msg)]


def test_another_heads_bag_replays_through_its_topics_file(recorded: dict, tmp_path: Path) -> None:
    bag = tmp_path / "foreign.mcap"
    transcode_with_mcap_ros2(recorded["bag"], bag, rewrite=_foreign)
    text = f"""
name = "another head"
[head]
joint_states = "/head/joint_states"
pan_joint = "head_pan_joint"
tilt_joint = "head_tilt_joint"
pan_sign = -1.0
command = "/head/goal"
[stereo]
left_image = "/cam/left/image_raw"
right_image = "/cam/right/image_raw"
left_info = "/cam/left/camera_info"
right_info = "/cam/right/camera_info"
[audio]
topic = "/mic/audio"
info = "/mic/info"
left_channel = 3
right_channel = 1
[imu]
topic = "/imu/raw"
R_head_imu = {[list(r) for r in R_HEAD_IMU_REP103]}
"""
    path = tmp_path / "other_head.toml"
    path.write_text(text)
    topics = load_topics(path)
    rep = replay_bag(bag, topics, tmp_path / "rep", figures=False)
    live = recorded["live"]
    a, b = BVM.load(live.out_dir / "map.h5").state, BVM.load(rep.out_dir / "map.h5").state
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-5)
    assert [d.gaze_source for d in rep.diagnostics] == [d.gaze_source for d in live.diagnostics]
    np.testing.assert_allclose([d.gaze for d in rep.diagnostics], [d.gaze for d in live.diagnostics], atol=1e-9)
    assert rep.metrics["gaze"]["agreement"] == 1.0
    # with the simulator's topics file the same bag is refused, naming the missing topic
    with pytest.raises(ValueError, match="/joint_states"):
        replay_bag(bag, recorded["topics"], tmp_path / "rep2", figures=False)


def test_a_bag_without_run_config_replays_with_defaults(recorded: dict, tmp_path: Path) -> None:
    """Another robot's bag carries no bvm config: the defaults (paper grid) and the topics file's head."""
    bag = tmp_path / "plain.mcap"
    transcode_with_mcap_ros2(recorded["bag"], bag,
                             rewrite=lambda t, mt, m: [] if t == "/bvm/run_config" else [(t, mt, m)])
    rep = replay_bag(bag, recorded["topics"], tmp_path / "rep", config=ReplayConfig(duration_s=1.0, modality="vision"),
                     figures=False)
    assert rep.metrics["steps"] == 10
    saved = BVM.load(rep.out_dir / "map.h5")
    assert saved.spec.shape == (10, 360, 90)
    assert np.abs(saved.occupancy - 0.5).max() > 0.2
    cfg = json.loads((rep.out_dir / "config.json").read_text())
    assert cfg["recorded_run"] is False and cfg["exploration"]["pan_range_deg"] == [-160.0, 160.0]


def test_out_of_order_logging_is_sorted_by_header_stamps(recorded: dict, tmp_path: Path) -> None:
    """Messages logged out of order (late IMU and joint messages) replay as if in order."""
    pending: list = []

    def late(topic: str, msgtype: str, msg: dict) -> list:
        if topic in ("/imu/data", "/joint_states"):
            pending.append((topic, msgtype, msg))
            return []
        if topic == "/ground_truth/tf":  # once per step: the step's IMU and joint messages, newest first
            out = pending[::-1] + [(topic, msgtype, msg)]
            pending.clear()
            return out
        return [(topic, msgtype, msg)]

    bag = tmp_path / "late.mcap"
    transcode_with_mcap_ros2(recorded["bag"], bag, rewrite=late)
    rep = replay_bag(bag, recorded["topics"], tmp_path / "rep", figures=False)
    live = recorded["live"]
    a, b = BVM.load(live.out_dir / "map.h5").state, BVM.load(rep.out_dir / "map.h5").state
    np.testing.assert_allclose(b, a, rtol=0, atol=STATE_ATOL)


def test_sigterm_keeps_what_was_computed(recorded: dict, tmp_path: Path) -> None:
    """SIGTERM during a replay: the loop stops after its step and the results so far are written."""
    import os
    import signal

    def progress(done: int, total: int) -> None:
        if done == 7:
            os.kill(os.getpid(), signal.SIGTERM)

    rep = replay_bag(recorded["bag"], recorded["topics"], tmp_path / "rep", figures=False, progress=progress)
    assert rep.interrupted_by == "SIGTERM" and rep.exit_code == 143
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["steps"] == 7 and m["interrupted_by"] == "SIGTERM"
    assert len((tmp_path / "rep" / "gaze.csv").read_text().splitlines()) == 8
    # the map after 7 steps is the live map after 7 steps: replaying the first 0.7 s gives the same
    short = replay_bag(recorded["bag"], recorded["topics"], tmp_path / "short", figures=False,
                       config=ReplayConfig(duration_s=0.7))
    np.testing.assert_array_equal(BVM.load(tmp_path / "rep" / "map.h5").state,
                                  BVM.load(short.out_dir / "map.h5").state)


def test_map_bag_holds_the_map_as_point_clouds(recorded: dict, tmp_path: Path) -> None:
    """``--map-bag``: the map as sensor_msgs/PointCloud2 (1 Hz and the final map) and the gaze decisions."""
    from rosbags.highlevel import AnyReader

    from bvm.bags.messages import typestore
    from bvm.experiment.metrics import OCCUPIED_THRESHOLD
    from bvm.export import occupied_points

    rep = replay_bag(recorded["bag"], recorded["topics"], tmp_path / "rep", figures=False,
                     map_bag=tmp_path / "map.mcap")
    clouds, gaze = [], []
    with AnyReader([tmp_path / "map.mcap"], default_typestore=typestore()) as r:
        for conn, _, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            if conn.topic != "/tf_static":
                (clouds if conn.topic == "/bvm/map" else gaze).append(msg)
    assert len(clouds) == 3 and len(gaze) == len(rep.diagnostics)  # steps 0 and 10, and the last (19)
    last = clouds[-1]
    rec = np.frombuffer(np.asarray(last.data).tobytes(),
                        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("occupancy", "<f4")])
    pts, p = occupied_points(BVM.load(rep.out_dir / "map.h5").spec, BVM.load(rep.out_dir / "map.h5").occupancy,
                             threshold=OCCUPIED_THRESHOLD, frame="bvm")
    assert last.header.frame_id == "bvm_base" and rec.size == len(pts) > 0
    np.testing.assert_array_equal(np.column_stack([rec["x"], rec["y"], rec["z"]]), pts)
    np.testing.assert_array_equal(rec["occupancy"], p)
    assert [tuple(g.position) for g in gaze] == [d.gaze for d in rep.diagnostics]


def test_commands_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """bvm run --record, bvm replay, bvm export: exit 0, and the files they promise."""
    from bvm.cli import main

    bag = tmp_path / "run.mcap"
    assert main(["run", "single_speaker", "--duration", "0.3", "--modality", "vision", "--width", "64",
                 "--height", "48", "--out", str(tmp_path / "live"), "--record", str(bag)]) == 0
    assert "bag: " in capsys.readouterr().out and bag.is_file()
    # an existing bag is refused before the run, and nothing is left behind
    assert main(["run", "single_speaker", "--duration", "0.3", "--out", str(tmp_path / "live2"),
                 "--record", str(bag)]) == 2
    assert "--overwrite" in capsys.readouterr().err and not (tmp_path / "live2").exists()
    assert main(["replay", str(bag), "--topics", str(default_topics_path()), "--out", str(tmp_path / "rep"),
                 "--map-bag", str(tmp_path / "map.mcap")]) == 0
    out = capsys.readouterr().out
    assert "agreeing with the recorded commands: 3 of 3 steps" in out
    for name in ("map.h5", "gaze.csv", "metrics.json", "diagnostics.csv", "fig11_replay.png", "fig12_replay.png",
                 "panorama_replay.png", "config.json"):
        assert (tmp_path / "rep" / name).is_file(), name
    np.testing.assert_array_equal(BVM.load(tmp_path / "rep" / "map.h5").state,
                                  BVM.load(tmp_path / "live" / "map.h5").state)
    assert main(["export", str(tmp_path / "rep" / "map.h5"), "--format", "pcd"]) == 0
    assert (tmp_path / "rep" / "map.pcd").is_file()


def test_replay_can_let_vision_teach_audition(recorded: dict, tmp_path: Path) -> None:
    """``ReplayConfig(crossmodal=...)`` runs the audition adapter on a bag (bvm.loop.crossmodal): the
    detected blocks are considered, and its summary is in metrics.json; it needs both senses."""
    from bvm.loop import CrossModalConfig

    rep = replay_bag(recorded["bag"], recorded["topics"], tmp_path / "rep",
                     config=ReplayConfig(crossmodal=CrossModalConfig()), figures=False)
    a = rep.metrics["audition_adaptation"]
    assert 0 < a["n_blocks"] <= sum(dict(d.n_readings)["audition"] for d in rep.diagnostics)
    assert a["n_labelled"] == sum(d.audio_labels for d in rep.diagnostics)
    saved = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert saved["audition_adaptation"] == a
    with pytest.raises(ValueError, match="needs both vision and audition"):
        replay_bag(recorded["bag"], recorded["topics"], tmp_path / "rep2",
                   config=ReplayConfig(modality="audio", crossmodal=CrossModalConfig()), figures=False)
