"""Fixed-size ROS 2 messages packed as CDR with numpy, a whole window of them at once.

A message whose only strings are constant (its frame ids) has a fixed size, so the messages of
many rows are one numpy structured array laid out as CDR (little-endian, XCDR1) lays them out:
the encapsulation header, each primitive aligned to its size relative to the payload, strings as
a uint32 length (with the NUL) and their bytes.  :class:`Layout` describes one message type
field by field and packs rows into it; the rosbag2 export checks every layout once per export
against the rosbags serializer (:mod:`imusim.formats.rosbag2`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["Layout"]


class Layout:
    """The CDR layout of a fixed-size message: numeric fields at their offsets, constant strings.

    Offsets are those of the serialized message, which starts with the 4-byte encapsulation
    header (little-endian CDR); alignment counts from the end of that header.
    """

    def __init__(self, msgtype: str):
        self.msgtype = msgtype
        self._pos = 0
        self._fields: dict[str, tuple[int, str]] = {}
        self._consts: list[tuple[int, bytes]] = []

    def _align(self, size: int) -> int:
        self._pos += -self._pos % size
        return self._pos

    def add(self, name: str, kind: str, count: int = 1) -> Layout:
        """A primitive field (``"<f8"``, ``"<i4"``, ...), or ``count`` of them in a row."""
        size = np.dtype(kind).itemsize
        off = self._align(size)
        self._fields[name] = (4 + off, kind if count == 1 else f"({count},){kind}")
        self._pos = off + size * count
        return self

    def string(self, text: str) -> Layout:
        data = text.encode("utf-8") + b"\0"
        off = self._align(4)
        self._consts.append((4 + off, len(data).to_bytes(4, "little") + data))
        self._pos = off + 4 + len(data)
        return self

    def header(self, frame_id: str) -> Layout:
        """std_msgs/Header: builtin_interfaces/Time stamp (int32 sec, uint32 nanosec), frame_id."""
        return self.add("sec", "<i4").add("nanosec", "<u4").string(frame_id)

    def finish(self) -> Layout:
        self.size = 4 + self._pos
        self.dtype = np.dtype(
            {
                "names": list(self._fields),
                "formats": [f for _, f in self._fields.values()],
                "offsets": [o for o, _ in self._fields.values()],
                "itemsize": self.size,
            }
        )
        template = bytearray(self.size)
        template[:4] = b"\x00\x01\x00\x00"  # CDR, little-endian; options 0
        for off, data in self._consts:
            template[off : off + len(data)] = data
        self._template = np.frombuffer(bytes(template), dtype=np.uint8)
        return self

    def pack(self, stamps_ns: np.ndarray, **values) -> np.ndarray:
        """The messages of ``len(stamps_ns)`` rows: header stamps and the given fields."""
        n = len(stamps_ns)
        out = np.empty(n, dtype=self.dtype)
        out.view(np.uint8).reshape(n, self.size)[:] = self._template
        out["sec"] = stamps_ns // 1_000_000_000
        out["nanosec"] = stamps_ns % 1_000_000_000
        for name, value in values.items():
            out[name] = value
        return out
