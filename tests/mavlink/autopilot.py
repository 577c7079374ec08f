#!/usr/bin/env python3
"""An autopilot stand-in for vtrn's MAVLink tests (tests/it/mavlink.rs), with pymavlink.

On 127.0.0.1 only. Binds one UDP socket on an ephemeral port and prints
`{"port": N}`; waits for a line on stdin (vtrn's side is ready); sends the
scenario's messages to vtrn's `udpin` port from that socket; then, for
`--listen-s` seconds (bounded), decodes what vtrn sends to the socket (its
MavlinkOut output and its COMMAND_ACKs) and prints one JSON report.

Scenarios:
  telemetry  unsigned link: attitude, quaternion, distance sensors (down in range,
             down out of range, forward), GLOBAL_POSITION_INT, VFR_HUD, a heartbeat,
             two wrong senders, a truncated frame, a CRC-corrupted frame, and
             --garbage datagrams of seeded random bytes (first byte never a start byte).
  security   signed link (--key-hex): a signed attitude; resets unsigned, signed with
             another key, signed (COMMAND_LONG), the same bytes replayed, signed
             (COMMAND_INT), signed for another system; a signed unsupported command;
             an unsigned attitude.  vtrn's messages are decoded with the key, unsigned
             ones rejected, so the report's `bad` counts anything vtrn failed to sign.
"""
import argparse
import json
import math
import random
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

SIGNING_EPOCH = 1420070400
VTRN_SYS, VTRN_COMP = 1, 197
RESET_LAT, RESET_LON, RESET_SIGMA = 47.2512345, 9.3398765, 25.0
MAV_CMD_EXTERNAL_POSITION_ESTIMATE = 43003
MAV_CMD_USER_1 = 31010


def endpoint(sys_id=1, comp_id=1, key=None, link_id=0):
    """A pymavlink encoder/decoder for one (system, component), signing with `key`."""
    mav = mavlink2.MAVLink(None, srcSystem=sys_id, srcComponent=comp_id)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - SIGNING_EPOCH) * 100000)
    return mav


def telemetry(ap, args):
    """Frames of the telemetry scenario, in order (see the module docs)."""
    out = [
        ap.heartbeat_encode(2, 3, 0, 0, 4, 3).pack(ap),
        ap.attitude_encode(1000, 0.1, -0.05, 1.2, 0.0, 0.0, 0.0).pack(ap),
        ap.attitude_quaternion_encode(1010, math.cos(0.25), 0.0, 0.0, math.sin(0.25), 0.0, 0.0, 0.0).pack(ap),
        ap.distance_sensor_encode(1020, 20, 4000, 1234, 0, 0, 25, 0).pack(ap),
        ap.distance_sensor_encode(1021, 20, 4000, 5000, 0, 0, 25, 0).pack(ap),
        ap.distance_sensor_encode(1022, 20, 4000, 800, 0, 0, 0, 0).pack(ap),
        ap.global_position_int_encode(1030, 472500000, 93400000, 1523450, 100000, 0, 0, 0, 0).pack(ap),
        ap.vfr_hud_encode(20.0, 20.0, 90, 50, 1600.0, 0.0).pack(ap),
    ]
    for sys_id, comp_id in ((42, 1), (1, 2)):
        other = endpoint(sys_id, comp_id)
        out.append(other.attitude_encode(1040, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0).pack(other))
    good = ap.attitude_encode(1050, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0).pack(ap)
    out.append(good[:-3])
    corrupt = bytearray(good)
    corrupt[12] ^= 0x40
    out.append(bytes(corrupt))
    rng = random.Random(7)
    for _ in range(args.garbage):
        junk = bytearray(rng.getrandbits(8) for _ in range(rng.randint(1, 300)))
        if junk[0] in (0xFD, 0xFE):
            junk[0] = 0x55
        out.append(bytes(junk))
    return out


def reset_long(mav, target=VTRN_SYS):
    return mav.command_long_encode(target, VTRN_COMP, MAV_CMD_EXTERNAL_POSITION_ESTIMATE, 0,
                                   0.0, 0.0, RESET_SIGMA, 0.0, RESET_LAT, RESET_LON, float("nan")).pack(mav)


def security(ap, args):
    """Frames of the security scenario, in order (see the module docs)."""
    key = bytes.fromhex(args.key_hex)
    other_key = bytes(b ^ 0xFF for b in key)
    plain = endpoint()
    forger = endpoint(key=other_key)
    # Packed in sending order: each signed frame's timestamp is one more than the last.
    attitude = ap.attitude_encode(2000, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(ap)
    signed_reset = reset_long(ap)
    return [
        attitude,
        reset_long(plain),
        reset_long(forger),
        signed_reset,
        signed_reset,
        ap.command_int_encode(VTRN_SYS, VTRN_COMP, 0, MAV_CMD_EXTERNAL_POSITION_ESTIMATE, 0, 0,
                              0.0, 0.0, RESET_SIGMA, 0.0, int(round(RESET_LAT * 1e7)),
                              int(round(RESET_LON * 1e7)), float("nan")).pack(ap),
        reset_long(ap, target=9),
        ap.command_long_encode(VTRN_SYS, VTRN_COMP, MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0).pack(ap),
        plain.attitude_encode(2010, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(plain),
    ]


def listen(sock, rx, seconds):
    """What vtrn sent within `seconds` (bounded in time and count)."""
    report = {"heartbeats": [], "gps": [], "odometry": [], "status": [], "acks": [], "bad": 0,
              "unsigned": 0, "heartbeat_type": None}
    t0 = time.monotonic()
    for _ in range(100000):
        left = seconds - (time.monotonic() - t0)
        if left <= 0:
            break
        sock.settimeout(left)
        try:
            data, _ = sock.recvfrom(65536)
        except socket.timeout:
            break
        for m in rx.parse_buffer(data) or []:
            record(report, m, time.monotonic() - t0)
    return report


def record(report, m, t):
    kind = m.get_type()
    if kind == "BAD_DATA":
        report["bad"] += 1
        return
    if not m.get_signed():
        report["unsigned"] += 1
    if kind == "HEARTBEAT":
        report["heartbeats"].append(t)
        report["heartbeat_type"] = [m.type, m.autopilot, m.system_status]
    elif kind == "GPS_INPUT":
        report["gps"].append({"lat": m.lat, "lon": m.lon, "fix_type": m.fix_type, "hdop": m.hdop,
                              "horiz_accuracy": m.horiz_accuracy, "ignore_flags": m.ignore_flags,
                              "satellites": m.satellites_visible, "time_week": m.time_week})
    elif kind == "ODOMETRY":
        report["odometry"].append({"x": m.x, "y": m.y, "frame": m.frame_id, "quality": m.quality,
                                   "cov": [m.pose_covariance[0], m.pose_covariance[1], m.pose_covariance[6]]})
    elif kind == "STATUSTEXT":
        report["status"].append(m.text)
    elif kind == "COMMAND_ACK":
        report["acks"].append([m.command, m.result])


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--vtrn", type=int, required=True, help="vtrn's udpin port on 127.0.0.1")
    p.add_argument("--scenario", choices=["telemetry", "security"], required=True)
    p.add_argument("--key-hex", help="the 32-byte signing key, 64 hex digits (security)")
    p.add_argument("--garbage", type=int, default=50)
    p.add_argument("--listen-s", type=float, default=3.5)
    args = p.parse_args()
    key = bytes.fromhex(args.key_hex) if args.key_hex else None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    print(json.dumps({"port": sock.getsockname()[1]}), flush=True)
    sys.stdin.readline()
    ap = endpoint(key=key)
    frames = telemetry(ap, args) if args.scenario == "telemetry" else security(ap, args)
    for f in frames:
        sock.sendto(f, ("127.0.0.1", args.vtrn))
        time.sleep(0.002)
    rx = endpoint(key=key)
    rx.signing.sign_outgoing = False
    print(json.dumps(listen(sock, rx, args.listen_s)), flush=True)


if __name__ == "__main__":
    main()
