"""Shared pieces of the bag tests: a short recorded simulated run, and an independent re-writer.

``transcode_with_mcap_ros2`` re-writes a bag message by message with ``mcap-ros2-support`` (its own
CDR encoder and message-definition parser, not rosbags'), optionally changing the messages on the
way: the "second, independent writer" of issue 16, and the way the tests make bags of other heads.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bvm.experiment import ExperimentConfig, run_experiment
from bvm.grid import GridSpec

#: A coarse grid and small images: a few seconds of fused run in seconds on 2 shared cores.
SMALL_GRID = GridSpec(n_rho=5, d_theta_deg=6.0, d_phi_deg=10.0)


def small_config(duration_s: float = 2.0, *, seed: int = 0, modality: str = "fused") -> ExperimentConfig:
    return ExperimentConfig(duration_s=duration_s, seed=seed, modality=modality, image_width_px=64,
                            image_height_px=48, grid=SMALL_GRID, snapshot_times_s=(1.0,))


def record_sim(out_dir: Path, bag: Path, config: ExperimentConfig) -> Any:
    """Run ``config`` live with a recorder writing ``bag``; returns the ExperimentResult."""
    from bvm.bags import SimRecorder

    return run_experiment(config, out_dir, figures=False, recorder=SimRecorder(bag))


def to_plain(msg: Any) -> Any:
    """A rosbags message as plain dicts / lists / bytes (what mcap_ros2's encoder takes)."""
    if dataclasses.is_dataclass(msg):
        return {f.name: to_plain(getattr(msg, f.name)) for f in dataclasses.fields(msg)}
    if isinstance(msg, np.ndarray):
        return msg.tobytes() if msg.dtype == np.uint8 else msg.tolist()
    if isinstance(msg, list):
        return [to_plain(x) for x in msg]
    return msg


Rewrite = Callable[[str, str, dict[str, Any]], list[tuple[str, str, dict[str, Any]]]]


def transcode_with_mcap_ros2(src: Path, dst: Path, *, rewrite: Rewrite | None = None) -> int:
    """Copy every message of ``src`` into the new MCAP file ``dst`` with mcap_ros2's writer; returns the count.

    ``rewrite(topic, msgtype, msg)`` may return other ``(topic, msgtype, msg)`` items instead.
    """
    from mcap_ros2.writer import Writer
    from rosbags.highlevel import AnyReader

    from bvm.bags.messages import typestore

    store = typestore()
    schemas: dict[str, Any] = {}
    n = 0
    with AnyReader([src], default_typestore=store) as reader, dst.open("wb") as fh:
        writer = Writer(fh)
        for conn, log_ns, raw in reader.messages():
            items = [(conn.topic, conn.msgtype, to_plain(reader.deserialize(raw, conn.msgtype)))]
            if rewrite is not None:
                items = rewrite(*items[0])
            for topic, msgtype, msg in items:
                if msgtype not in schemas:
                    text, _ = store.generate_msgdef(msgtype, ros_version=2)
                    schemas[msgtype] = writer.register_msgdef(msgtype, text)
                writer.write_message(topic, schemas[msgtype], msg, log_time=log_ns, publish_time=log_ns)
                n += 1
        writer.finish()
    return n
