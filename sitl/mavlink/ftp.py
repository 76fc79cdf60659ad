"""MAVFTP (FILE_TRANSFER_PROTOCOL) as an ArduPilot vehicle with an empty filesystem answers it: every
path is absent, so a client's parameter download over FTP fails at once and it falls back to
PARAM_REQUEST_LIST (MAVProxy and pymavlink do) instead of waiting out its retries.

The replies follow ArduPilot's GCS_FTP.cpp: the reply's sequence number is the request's + 1, with the
request's session and opcode in req_opcode; a NAK carries one error byte. Opening, listing, hashing,
creating or removing a path gets ERR_FileNotFound (ArduPilot's translation of ENOENT); reading or
writing without an open file gets ERR_FileNotFound too; ResetSessions, TerminateSession and None are
acknowledged; an opcode ArduPilot does not know (TruncateFile, ListDirectoryWithTime) gets ERR_Fail; a
stray ACK or NAK from the client is ignored. AUTOPILOT_VERSION does not advertise MAV_PROTOCOL_CAPABILITY_FTP.
"""

from __future__ import annotations

import enum
import struct

from sitl.mavlink.link import Link


class FtpOp(enum.IntEnum):
    """FILE_TRANSFER_PROTOCOL opcodes (mavlink.io/en/services/ftp.html)."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(enum.IntEnum):
    """The error byte of a NAK."""

    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


#: The header before the data: seq (uint16), session, opcode, size, req_opcode, burst_complete, padding,
#: offset (uint32), little-endian
HEADER = struct.Struct("<HBBBBBxI")
#: FILE_TRANSFER_PROTOCOL.payload length, bytes
PAYLOAD_LEN = 251
SEQ_MODULO = 1 << 16

ACKED = {FtpOp.NONE, FtpOp.TERMINATE_SESSION, FtpOp.RESET_SESSIONS}
NOT_FOUND = {FtpOp.LIST_DIRECTORY, FtpOp.OPEN_FILE_RO, FtpOp.READ_FILE, FtpOp.CREATE_FILE, FtpOp.WRITE_FILE,
             FtpOp.REMOVE_FILE, FtpOp.CREATE_DIRECTORY, FtpOp.REMOVE_DIRECTORY, FtpOp.OPEN_FILE_WO, FtpOp.RENAME,
             FtpOp.CALC_FILE_CRC32, FtpOp.BURST_READ_FILE}
IGNORED = {FtpOp.ACK, FtpOp.NAK}


def reply_payload(request: bytes) -> bytes | None:
    """The reply payload to a request payload, or None when ArduPilot sends none."""
    seq, session, opcode, _size, _req, _burst, offset = HEADER.unpack_from(bytes(request).ljust(HEADER.size, b"\0"))
    if opcode in IGNORED:
        return None
    if opcode in ACKED:
        reply_op, data = FtpOp.ACK, b""
    else:
        error = FtpError.FILE_NOT_FOUND if opcode in NOT_FOUND else FtpError.FAIL
        reply_op, data = FtpOp.NAK, bytes([error])
    head = HEADER.pack((seq + 1) % SEQ_MODULO, session, reply_op, len(data), opcode, 0,
                       offset if opcode in NOT_FOUND else 0)
    return (head + data).ljust(PAYLOAD_LEN, b"\0")


def handle(link: Link, msg) -> None:
    """FILE_TRANSFER_PROTOCOL from a client: the reply goes back to its system and component."""
    out = reply_payload(bytes(msg.payload))
    if out is not None:
        link.send(link.enc.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), list(out)))
