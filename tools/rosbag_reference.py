#!/usr/bin/env python3
"""What `rosbags` (PyPI, an independent pure-Python ROS bag reader) reads from a ROS 1 bag:
connections, message counts, time span, and every K-th message of each connection (time,
length, byte sum, and for nav_msgs/Odometry the decoded position). JSON on stdout.

  rosbag_reference.py BAG [--every K]
"""
import argparse
import json
from pathlib import Path

from rosbags.rosbag1 import Reader
from rosbags.typesys import Stores, get_typestore


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('--every', type=int, default=500)
    a = ap.parse_args()
    store = get_typestore(Stores.ROS1_NOETIC)
    out = {'connections': [], 'sampled': {}}
    with Reader(Path(a.bag)) as r:
        for c in r.connections:
            out['connections'].append({
                'id': c.id, 'topic': c.topic, 'type': c.msgtype.replace('/msg/', '/'),
                'md5sum': c.digest, 'messages': c.msgcount,
            })
        out['messages'] = r.message_count
        out['start_ns'] = r.start_time
        seen = {}
        for c, t, raw in r.messages():
            k = seen.get(c.id, 0)
            seen[c.id] = k + 1
            if k % a.every:
                continue
            m = {'index': k, 't_ns': t, 'len': len(raw), 'sum': sum(raw) % (1 << 32)}
            if c.msgtype == 'nav_msgs/msg/Odometry':
                msg = store.deserialize_ros1(raw, c.msgtype)
                p = msg.pose.pose.position
                m['position'] = [p.x, p.y, p.z]
            out['sampled'].setdefault(str(c.id), []).append(m)
    print(json.dumps(out))


if __name__ == '__main__':
    main()
