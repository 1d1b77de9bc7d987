"""The CAN codec against the DBC: round trips, range errors, counters and checksums."""

import math

import can
import pytest

from needle_driver.codes import CommandMode
from needle_driver.protocol import (
    AliveCounter,
    Protocol,
    ProtocolError,
    crc8,
    frame_checksum,
)

PROTOCOL = Protocol()


def test_crc8_is_sae_j1850():
    assert crc8(b"123456789") == 0x4B  # the catalogued check value of CRC-8/SAE-J1850
    assert crc8(b"") == 0x00


def test_command_round_trip_within_resolution():
    frame = PROTOCOL.command(-7.4321, 0.08123, 1.2345, CommandMode.INSERT, 9)
    assert frame.arbitration_id == 0x100 and len(frame.data) == 8
    command = PROTOCOL.decode_command(frame)
    assert command.tendon_force == pytest.approx(-7.4321, abs=0.0005)
    assert command.insertion_depth == pytest.approx(0.08123, abs=0.5e-5)
    assert command.twist == pytest.approx(1.2345, abs=0.5e-4)
    assert (command.mode, command.counter) == (CommandMode.INSERT, 9)


def test_status_round_trip_within_resolution():
    frame = PROTOCOL.status(3.217, 0.1234, -2.5, 1, 0, 15)
    status = PROTOCOL.decode_status(frame)
    assert status.measured_force == pytest.approx(3.217, abs=0.001)
    assert status.measured_depth == pytest.approx(0.1234, abs=0.5e-5)
    assert status.measured_twist == pytest.approx(-2.5, abs=0.00025)
    assert (status.state, status.fault_code, status.counter) == (1, 0, 15)


@pytest.mark.parametrize(
    "values, named",
    [
        ((12.5, 0.01, 0.0), "TendonForce"),
        ((-12.5, 0.01, 0.0), "TendonForce"),
        ((1.0, -0.001, 0.0), "InsertionDepth"),
        ((1.0, 0.25, 0.0), "InsertionDepth"),
        ((1.0, 0.01, 4.0), "Twist"),
        ((math.nan, 0.01, 0.0), "TendonForce"),
        ((1.0, math.inf, 0.0), "InsertionDepth"),
    ],
)
def test_out_of_range_values_are_errors_not_clipped(values, named):
    with pytest.raises(ProtocolError, match=named):
        PROTOCOL.command(*values, CommandMode.INSERT, 0)


def test_corrupted_frames_are_rejected():
    frame = PROTOCOL.status(1.0, 0.01, 0.0, 1, 0, 3)
    frame.data[2] ^= 0x01
    with pytest.raises(ProtocolError, match="bad checksum"):
        PROTOCOL.decode_status(frame)
    short = can.Message(arbitration_id=0x101, data=bytes(7), is_extended_id=False)
    with pytest.raises(ProtocolError, match="7 bytes"):
        PROTOCOL.decode_status(short)
    command = PROTOCOL.command(1.0, 0.01, 0.0, CommandMode.INSERT, 3)
    with pytest.raises(ProtocolError, match="is not ActuatorStatus"):
        PROTOCOL.decode_status(command)


def test_a_frame_with_a_good_checksum_over_a_value_outside_the_dbc_is_rejected():
    """TendonForce is 16 bits of 1 mN: the bits hold up to 32.767 N, the DBC allows 12 N."""
    frame = PROTOCOL.command(1.0, 0.01, 0.0, CommandMode.INSERT, 3)
    data = bytearray(frame.data)
    data[0:2] = (17950).to_bytes(2, "little", signed=True)
    data[-1] = frame_checksum(0x100, bytes(data))
    forged = can.Message(arbitration_id=0x100, data=data, is_extended_id=False)
    with pytest.raises(ProtocolError,
                       match=r"NeedleCommand.TendonForce: 17.95 outside \[-12, 12\]"):
        PROTOCOL.decode_command(forged)


@pytest.mark.parametrize("change", ["extended", "remote"])
def test_extended_and_remote_frames_are_never_decoded(change):
    frame = PROTOCOL.status(1.0, 0.01, 0.0, 1, 0, 3)
    if change == "extended":
        frame.is_extended_id = True
    else:
        frame.is_remote_frame = True
    with pytest.raises(ProtocolError, match=change):
        PROTOCOL.decode_status(frame)


def test_checksum_covers_the_frame_id():
    frame = PROTOCOL.command(1.0, 0.01, 0.0, CommandMode.INSERT, 3)
    data = bytes(frame.data)
    assert data[-1] == frame_checksum(0x100, data)
    assert frame_checksum(0x101, data) != data[-1]


def test_alive_counter_wraps_through_all_sixteen_values():
    counter = AliveCounter()
    values = [counter.next() for _ in range(34)]
    assert values[:16] == list(range(16)) and values[16:32] == list(range(16))
