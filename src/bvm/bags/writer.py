"""``BagWriter``: writes ROS 2 bags that ``ros2 bag``, Foxglove and RViz read, without a ROS install.

Two layouts, chosen by the path:

- ``run.mcap``: one MCAP file (profile ``ros2``, schemas ``ros2msg``, messages ``cdr``), written with the
  ``mcap`` library (Foxglove's reference implementation; LZ4 chunks);
- any other path: a rosbag2 directory (``metadata.yaml`` + MCAP storage) written by ``rosbags``.

Messages are serialised to CDR by ``rosbags`` in both cases (numpy arrays go through as blocks, so
images cost a copy, not a Python loop). The log time of each message is its header stamp (or the
time given). The bag is written under ``<path>.partial`` and moved into place by :meth:`close`, so a
crash never leaves a half-written bag at ``path``.

>>> import tempfile, pathlib
>>> from bvm.bags.messages import MSG, string_msg
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> with BagWriter(d / "x.mcap") as w:
...     w.write("/note", MSG["string"], string_msg("hello"), 0)
>>> sorted(p.name for p in d.iterdir())
['x.mcap']
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from bvm.bags.messages import typestore

__all__ = ["BagWriter", "MCAP_CHUNK_BYTES"]

#: MCAP chunk size (bytes): a few stereo pairs per chunk, so the index stays small.
MCAP_CHUNK_BYTES = 4 * 1024 * 1024


class BagWriter:
    """Write messages to a new bag at ``path`` (``.mcap`` file or rosbag2 directory; module doc).

    ``overwrite``: replace an existing bag; otherwise an existing path is a FileExistsError.
    """

    def __init__(self, path: str | os.PathLike[str], *, overwrite: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"bag {self.path} exists; pass --overwrite to replace it")
        self.single_file = self.path.suffix == ".mcap"
        self._tmp = self.path.with_name(self.path.name + ".partial")
        _remove(self._tmp)
        self._store = typestore()
        self._channels: dict[str, Any] = {}
        self._closed = False
        if self.single_file:
            from mcap.writer import CompressionType, Writer

            self._fh = self._tmp.open("wb")
            self._mcap = Writer(self._fh, chunk_size=MCAP_CHUNK_BYTES, compression=CompressionType.LZ4)
            self._mcap.start(profile="ros2", library="bvm (rosbags CDR, mcap)")
            self._schemas: dict[str, int] = {}
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            self._bag = Writer(self._tmp, version=9, storage_plugin=StoragePlugin.MCAP)
            self._bag.open()

    def _channel(self, topic: str, msgtype: str) -> Any:
        ch = self._channels.get(topic)
        if ch is not None:
            if ch[0] != msgtype:
                raise ValueError(f"topic {topic} already carries {ch[0]}, not {msgtype}")
            return ch[1]
        if self.single_file:
            sid = self._schemas.get(msgtype)
            if sid is None:
                text, _ = self._store.generate_msgdef(msgtype, ros_version=2)
                sid = self._mcap.register_schema(name=msgtype, encoding="ros2msg", data=text.encode())
                self._schemas[msgtype] = sid
            handle = self._mcap.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        else:
            handle = self._bag.add_connection(topic, msgtype, typestore=self._store)
        self._channels[topic] = (msgtype, handle)
        return handle

    def write(self, topic: str, msgtype: str, msg: Any, ns: int) -> None:
        """Serialise ``msg`` (a ``typestore()`` message of ``msgtype``) on ``topic`` at log time ``ns``."""
        if self._closed:
            raise ValueError(f"bag {self.path} is closed")
        handle = self._channel(topic, msgtype)
        data = self._store.serialize_cdr(msg, msgtype)
        if self.single_file:
            self._mcap.add_message(channel_id=handle, log_time=int(ns), data=bytes(data), publish_time=int(ns))
        else:
            self._bag.write(handle, int(ns), data)

    def close(self) -> Path:
        """Finish the bag and move it to ``path``; returns ``path``."""
        if self._closed:
            return self.path
        self._closed = True
        if self.single_file:
            self._mcap.finish()
            self._fh.close()
        else:
            self._bag.close()
        _remove(self.path)
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the partial bag (``path`` is left as it was)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.single_file:
                self._fh.close()
            else:
                self._bag.close()
        finally:
            _remove(self._tmp)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
