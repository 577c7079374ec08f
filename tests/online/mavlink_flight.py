#!/usr/bin/env python3
"""An autopilot flying a recorded flight for `vtrn nav --follow` over MAVLink
(tests/it/online_mavlink.rs), with pymavlink, on 127.0.0.1 only.

Binds one UDP socket on an ephemeral port and prints `{"port": N}`; waits for a line
on stdin (vtrn is listening); then sends the rows of --telemetry at their times /
--speed from that socket to vtrn's udpin port: ATTITUDE (roll/pitch/yaw, time_boot_ms =
t_s * 1000), DISTANCE_SENSOR facing down (agl_m in cm, min 1 cm, max 655 m), ALTITUDE
(altitude_amsl = alt_m); meanwhile, and for --listen-s after the last row (bounded),
it decodes what vtrn sends (HEARTBEAT, STATUSTEXT, ODOMETRY, GPS_INPUT) and prints one
JSON report: each message's arrival time (s since the first row) and fields.
"""
import argparse
import csv
import json
import math
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def frames_of(r, ap):
    """The messages of one telemetry row."""
    t_ms = int(round(float(r["t_s"]) * 1000))
    out = []
    if r.get("roll_deg"):
        rad = [math.radians(float(r[k])) for k in ("roll_deg", "pitch_deg", "yaw_deg")]
        out.append(ap.attitude_encode(t_ms, rad[0], rad[1], rad[2], 0.0, 0.0, 0.0))
    if r.get("agl_m"):
        cm = int(round(float(r["agl_m"]) * 100))
        out.append(ap.distance_sensor_encode(t_ms, 1, 65500, min(cm, 65535), 0, 0, 25, 0))
    if r.get("alt_m"):
        a = float(r["alt_m"])
        out.append(ap.altitude_encode(t_ms * 1000, a, a, a, a, 0.0, 0.0))
    return [m.pack(ap) for m in out]


def receive(sock, rx, report, t0):
    """Decodes every datagram queued on `sock` into the report."""
    while True:
        try:
            data, _ = sock.recvfrom(65536)
        except BlockingIOError:
            return
        for m in rx.parse_buffer(data) or []:
            t = time.monotonic() - t0
            name = m.get_type()
            if name == "HEARTBEAT":
                report["heartbeat"].append({"t": t, "state": m.system_status})
            elif name == "STATUSTEXT":
                report["statustext"].append({"t": t, "text": m.text})
            elif name == "ODOMETRY":
                report["odometry"].append({"t": t, "x": m.x, "y": m.y, "cov_xx": m.pose_covariance[0],
                                           "cov_yy": m.pose_covariance[6], "quality": m.quality})
            elif name == "GPS_INPUT":
                report["gps_input"].append({"t": t, "fix_type": m.fix_type, "lat": m.lat, "lon": m.lon,
                                            "horiz_accuracy": m.horiz_accuracy})


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--vtrn", type=int, required=True, help="vtrn's udpin port on 127.0.0.1")
    p.add_argument("--telemetry", required=True)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--listen-s", type=float, default=2.0)
    a = p.parse_args()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    print(json.dumps({"port": sock.getsockname()[1]}), flush=True)
    sys.stdin.readline()
    ap = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink2.MAVLink(None)
    rx.robust_parsing = True
    report = {"heartbeat": [], "statustext": [], "odometry": [], "gps_input": [], "sent": 0}
    tel = rows(a.telemetry)
    t0 = time.monotonic()
    first = float(tel[0]["t_s"])
    for r in tel:
        due = t0 + (float(r["t_s"]) - first) / a.speed
        while time.monotonic() < due:
            receive(sock, rx, report, t0)
            time.sleep(min(0.005, max(0.0, due - time.monotonic())))
        for frame in frames_of(r, ap):
            sock.sendto(frame, ("127.0.0.1", a.vtrn))
            report["sent"] += 1
    end = time.monotonic() + a.listen_s
    while time.monotonic() < end:
        receive(sock, rx, report, t0)
        time.sleep(0.005)
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
