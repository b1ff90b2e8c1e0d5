"""TensorBoard event files of scalar metrics, written on the host between jitted chunks,
without TensorFlow or tensorboard installed.

An event file is a sequence of TFRecords (length, masked CRC32C of the length, payload,
masked CRC32C of the payload), each payload a serialized `tensorflow.Event` protobuf:
the first holds `file_version`, the others a `Summary` of `simple_value`s at a step.
Only those few protobuf fields are encoded here (tensorboard's `EventAccumulator` reads
them; `read_scalars` decodes them back, checksums included, without tensorboard).
"""

import socket
import struct
import time
from pathlib import Path


def _crc32c_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli) of `data`, as TFRecords use it."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        bits, value = value & 0x7F, value >> 7
        out.append(bits | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _varint(field << 3 | 2) + _varint(len(payload)) + payload


def event_bytes(wall_time: float, step: int, scalars: dict[str, float] | None = None,
                file_version: str | None = None) -> bytes:  # fmt: skip
    """A serialized Event: wall_time (1, double), step (2, int64), file_version (3) or a
    summary (5) of values with tag (1) and simple_value (2, float)."""
    out = b"\x09" + struct.pack("<d", wall_time) + b"\x10" + _varint(step)
    if file_version is not None:
        out += _length_delimited(3, file_version.encode())
    if scalars:
        values = b"".join(
            _length_delimited(
                1, _length_delimited(1, tag.encode()) + b"\x15" + struct.pack("<f", value)
            )
            for tag, value in scalars.items()
        )
        out += _length_delimited(5, values)
    return out


def record_bytes(payload: bytes) -> bytes:
    """One TFRecord around `payload`."""
    length = struct.pack("<Q", len(payload))
    return (
        length
        + struct.pack("<I", masked_crc32c(length))
        + payload
        + struct.pack("<I", masked_crc32c(payload))
    )


class EventWriter:
    """Appends scalar summaries to one TensorBoard event file in `log_dir`.

    Example:
        >>> with EventWriter("runs/x/tensorboard") as w:
        ...     w.scalars(step=1024, values={"train/episode_return": 12.5})
    """

    def __init__(self, log_dir: str | Path):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        name = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}"
        self.path = self.log_dir / name
        self._file = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        self._file.write(record_bytes(event_bytes(time.time(), 0, file_version="brain.Event:2")))

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """Write `values` (tag -> number; non-finite ones included as they are) at `step`."""
        floats = {tag: float(v) for tag, v in values.items()}
        self._file.write(record_bytes(event_bytes(time.time(), int(step), floats)))
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _fields(data: bytes):
    """(field number, wire type, value) of a protobuf message's fields."""
    pos = 0
    while pos < len(data):
        key, pos = _read_varint(data, pos)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _read_varint(data, pos)
        elif wire == 1:
            value, pos = data[pos : pos + 8], pos + 8
        elif wire == 2:
            size, pos = _read_varint(data, pos)
            value, pos = data[pos : pos + size], pos + size
        elif wire == 5:
            value, pos = data[pos : pos + 4], pos + 4
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")
        yield field, wire, value


def _read_varint(data: bytes, pos: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, pos


def read_scalars(path: str | Path) -> list[tuple[int, str, float]]:
    """(step, tag, value) of every scalar in an event file, in file order.

    Raises:
        ValueError: a record whose length or payload fails its checksum, or a truncated file.
    """
    data = Path(path).read_bytes()
    out, pos = [], 0
    while pos < len(data):
        if pos + 12 > len(data):
            raise ValueError(f"{path}: truncated record header at byte {pos}")
        length = data[pos : pos + 8]
        (size,) = struct.unpack("<Q", length)
        if struct.unpack("<I", data[pos + 8 : pos + 12])[0] != masked_crc32c(length):
            raise ValueError(f"{path}: bad length checksum at byte {pos}")
        payload = data[pos + 12 : pos + 12 + size]
        crc = data[pos + 12 + size : pos + 16 + size]
        if len(crc) < 4 or struct.unpack("<I", crc)[0] != masked_crc32c(payload):
            raise ValueError(f"{path}: bad or truncated payload at byte {pos}")
        pos += 16 + size
        step, summary = 0, None
        for field, _, value in _fields(payload):
            if field == 2:
                step = value
            elif field == 5:
                summary = value
        for field, _, value in _fields(summary or b""):
            if field != 1:
                continue
            tag, number = None, None
            for f, _, v in _fields(value):
                if f == 1:
                    tag = v.decode()
                elif f == 2:
                    (number,) = struct.unpack("<f", v)
            out.append((step, tag, number))
    return out
