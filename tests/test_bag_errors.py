"""Bad bags (issue 16): each gets one clear error line naming the topic or the byte offset.

The bags are a short recording broken on purpose while being re-written (bag_helpers).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from bag_helpers import record_sim, small_config, transcode_with_mcap_ros2

from bvm.bags import load_topics, read_bag
from bvm.bags.messages import MSG
from bvm.bags.topics import default_topics_path
from bvm.cli import main


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("errbag")
    record_sim(root / "live", root / "run.mcap", small_config(1.0, modality="fused"))
    return root / "run.mcap"


@pytest.fixture(scope="module")
def topics():
    return load_topics(default_topics_path())


def _broken(bag: Path, tmp_path: Path, rewrite) -> Path:
    out = tmp_path / "broken.mcap"
    transcode_with_mcap_ros2(bag, out, rewrite=rewrite)
    return out


def _drop(*names: str):
    return lambda t, mt, m: [] if t in names else [(t, mt, m)]


def test_missing_topic_names_it(bag: Path, tmp_path: Path, topics) -> None:
    b = _broken(bag, tmp_path, _drop("/stereo/right/image_raw"))
    with pytest.raises(ValueError, match=r"no messages on /stereo/right/image_raw .*topics file"):
        read_bag(b, topics)
    read_bag(b, topics, vision=False)  # a sensor that is not used need not be there


def test_missing_camera_info(bag: Path, tmp_path: Path, topics) -> None:
    b = _broken(bag, tmp_path, _drop("/stereo/left/camera_info"))
    with pytest.raises(ValueError, match=r"no CameraInfo on /stereo/left/camera_info"):
        read_bag(b, topics)


def test_camera_info_without_baseline(bag: Path, tmp_path: Path, topics) -> None:
    def no_tx(t, mt, m):
        if t == "/stereo/right/camera_info":
            p = list(m["p"])
            p[3] = 0.0
            m = dict(m, p=p)
        return [(t, mt, m)]

    with pytest.raises(ValueError, match=r"/stereo/right/camera_info: .*baseline"):
        read_bag(_broken(bag, tmp_path, no_tx), topics)


def test_unknown_image_encoding(bag: Path, tmp_path: Path, topics) -> None:
    def yuv(t, mt, m):
        return [(t, mt, dict(m, encoding="yuv422") if t == "/stereo/left/image_raw" else m)]

    with pytest.raises(ValueError, match=r"/stereo/left/image_raw: unknown image encoding 'yuv422'"):
        read_bag(_broken(bag, tmp_path, yuv), topics)


def test_wrong_audio_layout(bag: Path, tmp_path: Path, topics) -> None:
    def short(t, mt, m):
        if mt == MSG["audio"]:
            m = dict(m, audio={"data": m["audio"]["data"][:-1]})
        return [(t, mt, m)]

    with pytest.raises(ValueError, match=r"/audio/audio_stamped: .* not a whole number of 2-channel F64LE frames"):
        read_bag(_broken(bag, tmp_path, short), topics)


def test_unknown_audio_format_and_channels(bag: Path, tmp_path: Path, topics) -> None:
    def fmt(t, mt, m):
        return [(t, mt, dict(m, sample_format="U8") if mt == MSG["audio_info"] else m)]

    with pytest.raises(ValueError, match=r"/audio/audio_stamped: unknown audio sample format 'U8'"):
        read_bag(_broken(bag, tmp_path, fmt), topics)
    from dataclasses import replace

    three = replace(topics, audio=replace(topics.audio, left_channel=2))
    with pytest.raises(ValueError, match=r"/audio/audio_stamped has 2 channels; left_channel = 2"):
        read_bag(bag, three)


def test_compressed_audio_is_refused(bag: Path, tmp_path: Path, topics) -> None:
    def mp3(t, mt, m):
        return [(t, mt, dict(m, coding_format="mp3") if mt == MSG["audio_info"] else m)]

    with pytest.raises(ValueError, match=r"/audio/audio_info: coding_format 'mp3'"):
        read_bag(_broken(bag, tmp_path, mp3), topics)


def test_non_monotonic_stamps(bag: Path, tmp_path: Path, topics) -> None:
    count = {"n": 0}

    def back(t, mt, m):
        if t == "/joint_states":
            count["n"] += 1
            if count["n"] == 40:  # at about 0.4 s: stamped 0 s instead
                m = dict(m, header=dict(m["header"], stamp={"sec": 0, "nanosec": 0}))
        return [(t, mt, m)]

    b = _broken(bag, tmp_path, back)
    read_bag(b, topics)  # 0.4 s back is within max_reorder_s = 0.5 s: a late message, sorted by stamp
    from dataclasses import replace

    with pytest.raises(ValueError, match=r"non-monotonic header stamps on /joint_states: message 39 is stamped"):
        read_bag(b, replace(topics, max_reorder_s=0.1))


def test_wrong_message_type(bag: Path, topics) -> None:
    from dataclasses import replace

    wrong = replace(topics, imu=replace(topics.imu, topic="/joint_states"))
    with pytest.raises(ValueError, match=r"topic /joint_states carries sensor_msgs/msg/JointState, "
                                         r"expected sensor_msgs/msg/Imu"):
        read_bag(bag, wrong)


def test_truncated_file_names_the_offset(bag: Path, tmp_path: Path, topics) -> None:
    cut = tmp_path / "cut.mcap"
    data = bag.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(ValueError, match=r"truncated or damaged: .* byte offset \d+"):
        read_bag(cut, topics)


def test_cli_one_error_line(bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[:1000])
    rc = main(["replay", str(cut), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("bvm replay: error: bag ") and "byte offset" in err[0]
    rc = main(["replay", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "out2")])
    assert rc == 2 and "not found" in capsys.readouterr().err
