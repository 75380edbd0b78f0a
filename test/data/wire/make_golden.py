#!/usr/bin/env python3
"""Writes the golden frames of docs/protocol.md (protocol version 2),
independently of the C code.

Layout from docs/protocol.md, packed with Python's struct; CRC-16/CCITT-FALSE
from binascii.crc_hqx (init 0xFFFF). Run from anywhere; writes next to itself.
Each frame is one .hex file: the frame's bytes as hex pairs separated by
spaces, on one line. docs/protocol.md ("Example frames") shows what each
frame holds; test/wire and test/io decode them.
"""
import binascii
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
VERSION = 2


def frame(ftype, payload):
    body = bytes([VERSION, ftype, len(payload)]) + payload
    crc = binascii.crc_hqx(body, 0xFFFF)
    return bytes([0xBA, 0x11]) + body + struct.pack("<H", crc)


def packed_res(res):
    return res[0] | (res[1] << 2) | (res[2] << 4)


def sample(addr, status, mlx_status, gain, hallconf, res, osr, dig_filt, raw, sample_utime):
    """One 16-byte DATA sample."""
    out = struct.pack("<BBBBBBHHHI", addr, status, mlx_status, (gain << 4) | hallconf, packed_res(res),
                      osr | (dig_filt << 2), *raw, sample_utime)
    assert len(out) == 16
    return out


def period_us(osr, dig_filt):
    """Datasheet conversion sequence: 220 + 360 + 3 axes x (67 + 64 2^OSR (2 + 2^DIG_FILT)) + 100 us."""
    return 220 + 360 + 3 * (67 + 64 * 2 ** osr * (2 + 2 ** dig_filt)) + 100


def info_sensor(addr, status, gain, hallconf, res, osr, dig_filt):
    """One 9-byte INFO sensor entry."""
    out = struct.pack("<BBBBBBBH", addr, status, gain, hallconf, packed_res(res), osr, dig_filt,
                      period_us(osr, dig_filt))
    assert len(out) == 9
    return out


def write(name, data):
    with open(os.path.join(HERE, name + ".hex"), "w") as f:
        f.write(" ".join("%02x" % b for b in data) + "\n")


assert binascii.crc_hqx(b"123456789", 0xFFFF) == 0x29B1
assert period_us(0, 2) == 2033 and period_us(1, 1) == 2417

# data_4: seq 7, frame closed at board_utime 123456789 us; four sensors,
# GAIN_SEL 7, HALLCONF 0xC, each with the board time of the end of its
# conversion (sample_utime).
#  0x0C ok, RES 0, OSR 0, DIG_FILT 2: x = +100, y = -200 (0xFF38), z = +1000
#       counts, conversion ended at 123456000.
#  0x0D saturated (status 6): x at the RES 0 limit 0x7FFF, the other words as
#       read; ended at 123456250.
#  0x0E no sample (status 7): zero words, sample_utime 0.
#  0x0F ok, RES 2/2/3, OSR 1, DIG_FILT 1: x = +1, y = -1, z = +2 counts
#       (offsets 32768/32768/16384); ended at 123456700.
data4 = struct.pack("<IIB", 7, 123456789, 4)
data4 += sample(0x0C, 0, 0x22, 7, 0xC, (0, 0, 0), 0, 2, (100, 0xFF38, 1000), 123456000)
data4 += sample(0x0D, 6, 0x22, 7, 0xC, (0, 0, 0), 0, 2, (0x7FFF, 0x0123, 0xFE00), 123456250)
data4 += sample(0x0E, 7, 0x00, 7, 0xC, (0, 0, 0), 0, 2, (0, 0, 0), 0)
data4 += sample(0x0F, 0, 0x22, 7, 0xC, (2, 2, 3), 1, 1, (32768 + 1, 32768 - 1, 16384 + 2), 123456700)
assert len(data4) == 9 + 16 * 4
write("data_4", frame(0x01, data4))

# info_4: firmware 1.1.0, protocol 2, 1000000 baud, 400 kHz, board_utime 1000;
# sensors 0x0C..0x0E ok at GAIN_SEL 7, HALLCONF 0xC, RES 0, OSR 0, DIG_FILT 2
# (the firmware defaults), 0x0F ok at GAIN_SEL 5, RES 1/1/2, OSR 1,
# DIG_FILT 1. Periods 2033 us (OSR 0, DIG_FILT 2) and 2417 us (OSR 1,
# DIG_FILT 1): conversion_us, the longest, is 2417.
info = struct.pack("<BBBBIHHIBB", 1, 1, 0, 2, 1000000, 400, period_us(1, 1), 1000, 4, 0)
for addr in range(0x0C, 0x0F):
    info += info_sensor(addr, 0, 7, 0xC, (0, 0, 0), 0, 2)
info += info_sensor(0x0F, 0, 5, 0xC, (1, 1, 2), 1, 1)
assert len(info) == 18 + 9 * 4
write("info_4", frame(0x02, info))

# error_nack: seq 42, board_utime 5000000, sensor 0x0E not acknowledged
# (Wire code 2), third consecutive failure.
write("error_nack", frame(0x03, struct.pack("<IIBBBB", 42, 5000000, 0x0E, 1, 2, 3)))

# cmd_query_info: host to board, empty payload.
write("cmd_query_info", frame(0x10, b""))

# cmd_set_settings: host to board, every sensor (address 0): GAIN_SEL 5,
# HALLCONF 0xC, RES 1/1/2, OSR 1, DIG_FILT 1 (6 bytes: address,
# GAIN_SEL << 4 | HALLCONF, packed RES, OSR, DIG_FILT, reserved 0).
write("cmd_set_settings", frame(0x12, struct.pack("<BBBBBB", 0, (5 << 4) | 0xC, packed_res((1, 1, 2)), 1, 1, 0)))
