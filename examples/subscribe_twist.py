"""Print N twists of robot/cmd_vel, zenoh alone: subscribe_twist.py [ENDPOINT [N [TIMEOUT_S]]]."""
import queue
import struct
import sys

import zenoh

endpoint, count, timeout = [*sys.argv[1:], "tcp/127.0.0.1:7447", "10", "10"][:3]
conf = zenoh.Config.from_json5(  # a client of one router on loopback, no multicast scouting
    f'{{mode: "client", connect: {{endpoints: ["{endpoint}"]}}, '
    "scouting: {multicast: {enabled: false}}}")
samples: queue.Queue = queue.Queue()
with zenoh.open(conf) as session, session.declare_subscriber("robot/cmd_vel", samples.put):
    for _ in range(int(count)):  # CDR: a 4-byte header, linear x y z, angular x y z (float64 LE)
        try:
            payload = samples.get(timeout=float(timeout)).payload.to_bytes()
        except queue.Empty:
            sys.exit(f"no twist within {timeout} s")
        vx, vy, _, _, _, wz = struct.unpack_from("<6d", payload, 4)
        print(f"vx {vx:+.3f} m/s  vy {vy:+.3f} m/s  wz {wz:+.3f} rad/s")
