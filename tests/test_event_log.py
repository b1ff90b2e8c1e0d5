"""algos/event_log.py: TensorBoard event files written and read back without tensorboard."""

import struct

import numpy as np
import pytest

from algos import event_log


def test_crc32c_check_value():
    # The CRC-32C check value of "123456789" (RFC 3720, B.4).
    assert event_log.crc32c(b"123456789") == 0xE3069283


def test_scalars_round_trip_in_order(tmp_path):
    with event_log.EventWriter(tmp_path) as w:
        w.scalars(0, {"train/return": 1.5, "train/crash_rate": 0.25})
        w.scalars(2**40, {"train/return": -3.0, "train/nan": float("nan")})
    (path,) = tmp_path.glob("events.out.tfevents.*")
    got = event_log.read_scalars(path)
    assert got[:3] == [(0, "train/return", 1.5), (0, "train/crash_rate", 0.25),
                       (2**40, "train/return", -3.0)]  # fmt: skip
    assert got[3][:2] == (2**40, "train/nan") and np.isnan(got[3][2])


def test_event_encoding_is_protobufs():
    # Event{wall_time: 1.0, step: 300, summary{value{tag: "a", simple_value: 2.0}}}
    expected = (
        b"\x09" + struct.pack("<d", 1.0) + b"\x10\xac\x02"
        + b"\x2a\x0a" + b"\x0a\x08" + b"\x0a\x01a" + b"\x15" + struct.pack("<f", 2.0)
    )  # fmt: skip
    assert event_log.event_bytes(1.0, 300, {"a": 2.0}) == expected


def test_corrupt_file_is_reported(tmp_path):
    with event_log.EventWriter(tmp_path) as w:
        w.scalars(1, {"x": 1.0})
    (path,) = tmp_path.glob("events.out.tfevents.*")
    data = bytearray(path.read_bytes())
    data[-6] ^= 0xFF  # inside the last payload
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="bad or truncated payload"):
        event_log.read_scalars(path)
    path.write_bytes(bytes(data[:-2]))
    with pytest.raises(ValueError, match="bad or truncated"):
        event_log.read_scalars(path)
