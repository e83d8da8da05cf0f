#!/usr/bin/env python3
"""Writes a camreg capture folder out as a RealSense-style ROS bag recording, with `rosbags`
(PyPI, an independent ROS 1 bag writer), so that `camreg capture --backend bag` can be tested on a
bag camreg did not write itself.

The recording plays a robot that stands at each frame's pose for --hold seconds and moves to the
next in --move seconds, while the camera streams at --fps (frames taken while moving show the
last station's picture: they must be dropped as moving). The robot's flange poses go to a
`camreg igtl listen`-style JSON-lines log (--poses-out, mm, seconds), or with --pose-topic into
the bag as geometry_msgs/PoseStamped (metres).

Layouts:
  rs   the RealSense SDK recorder: /device_0/sensor_1/Color_0/image/data (rgb8),
       /device_0/sensor_0/Depth_0/image/data (16UC1), …/info/camera_info, …/tf/0,
       /device_0/sensor_0/option/Depth Units/value (metres per count)
  ros  realsense-ros: /camera/color/image_raw (bgr8), /camera/aligned_depth_to_color/image_raw
       (16UC1, mm), …/camera_info

  write_realsense_bag.py CAPTURE --out rec.bag [--layout rs|ros] [--poses-out poses.jsonl]
      [--pose-topic /robot/flange_pose] [--fps 10] [--hold 0.6] [--move 0.4] [--t0 1.7e9]
      [--depth-half | --depth-offset-mm 15]
"""
import argparse
import json
from pathlib import Path

import numpy as np
from PIL import Image as PilImage
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS1_NOETIC)
T = STORE.types


def stamp(t_ns):
    return T['builtin_interfaces/msg/Time'](sec=int(t_ns // 10**9), nanosec=int(t_ns % 10**9))


def header(t_ns, frame, seq=0):
    return T['std_msgs/msg/Header'](seq=seq, stamp=stamp(t_ns), frame_id=frame)


def quaternion(r):
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        return ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s)
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (r[j, i] + r[i, j]) / s
    q[k] = (r[k, i] + r[i, k]) / s
    q[3] = (r[k, j] - r[j, k]) / s
    return tuple(q)


def camera_info(intr, t_ns, frame):
    d = list(intr.get('distortion', [0.0] * 5))
    k = [intr['fx'], 0.0, intr['cx'], 0.0, intr['fy'], intr['cy'], 0.0, 0.0, 1.0]
    p = [intr['fx'], 0.0, intr['cx'], 0.0, 0.0, intr['fy'], intr['cy'], 0.0, 0.0, 0.0, 1.0, 0.0]
    roi = T['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return T['sensor_msgs/msg/CameraInfo'](
        header=header(t_ns, frame), height=intr['height'], width=intr['width'],
        distortion_model='plumb_bob', D=np.array(d, dtype=np.float64),
        K=np.array(k, dtype=np.float64), R=np.eye(3).reshape(-1), P=np.array(p, dtype=np.float64),
        binning_x=0, binning_y=0, roi=roi)


def image(t_ns, frame, pixels, encoding, seq):
    h, w = pixels.shape[:2]
    data = np.ascontiguousarray(pixels)
    if data.dtype == np.uint16:
        data = data.astype('<u2')
    raw = data.tobytes()
    return T['sensor_msgs/msg/Image'](
        header=header(t_ns, frame, seq), height=h, width=w, encoding=encoding, is_bigendian=0,
        step=len(raw) // h, data=np.frombuffer(raw, dtype=np.uint8))


def undistort(xd, yd, d):
    k1, k2, p1, p2, k3 = d
    x, y = xd.copy(), yd.copy()
    for _ in range(20):
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x, y = (xd - dx) / radial, (yd - dy) / radial
    return x, y


def distort(x, y, d):
    k1, k2, p1, p2, k3 = d
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
    return (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)


def shifted_depth(dep, intr, offset):
    """The depth image a camera with the same intrinsics sees from `offset` (depth units) along
    the colour camera's +x: each colour depth pixel moved into it, the nearest kept."""
    d = (list(intr.get('distortion') or []) + [0.0] * 5)[:5]
    h, w = dep.shape
    v, u = np.mgrid[0:h, 0:w]
    ok = dep > 0
    z = dep[ok].astype(np.float64)
    xn, yn = undistort((u[ok] - intr['cx']) / intr['fx'], (v[ok] - intr['cy']) / intr['fy'], d)
    xs, ys = distort((xn * z - offset) / z, yn, d)
    ui = np.round(intr['fx'] * xs + intr['cx']).astype(int)
    vi = np.round(intr['fy'] * ys + intr['cy']).astype(int)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    out = np.zeros_like(dep)
    order = np.argsort(-z[inside], kind='stable')  # far first, the nearest written last
    out[vi[inside][order], ui[inside][order]] = dep[ok][inside][order]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('capture')
    ap.add_argument('--out', required=True)
    ap.add_argument('--layout', choices=['rs', 'ros'], default='rs')
    ap.add_argument('--poses-out')
    ap.add_argument('--pose-topic')
    ap.add_argument('--fps', type=float, default=10.0)
    ap.add_argument('--hold', type=float, default=0.6)
    ap.add_argument('--move', type=float, default=0.4)
    ap.add_argument('--t0', type=float, default=1.7e9)
    ap.add_argument('--depth-half', action='store_true',
                    help='rs layout: depth from its own imager at half resolution (same centre '
                         'and axes), so the reader must align it to colour')
    ap.add_argument('--depth-offset-mm', type=float, default=0.0,
                    help='rs layout: depth from its own imager with the colour intrinsics but its '
                         'centre this far along the colour camera\'s +x (a D4xx baseline), so '
                         'the reader must align it by the recorded extrinsics')
    a = ap.parse_args()
    cap = Path(a.capture)
    m = json.loads((cap / 'manifest.json').read_text())
    intr, frames = m['intrinsics'], m['frames']
    poses = [np.array(f['T_base_flange'], dtype=np.float64) for f in frames]
    period = a.hold + a.move
    t0 = int(round(a.t0 * 1e9))
    end = t0 + int(round((len(frames) * period - a.move) * 1e9))

    def station(t_ns):
        return min(max(int((t_ns - t0) // int(period * 1e9)), 0), len(frames) - 1)

    def robot_pose(t_ns):
        k = station(t_ns)
        into = (t_ns - t0) / 1e9 - k * period
        if into <= a.hold or k + 1 >= len(frames):
            return poses[k]
        f = (into - a.hold) / a.move
        p = poses[k].copy() if f < 0.5 else poses[k + 1].copy()
        p[:3, 3] = (1 - f) * poses[k][:3, 3] + f * poses[k + 1][:3, 3]
        return p

    rs = a.layout == 'rs'
    if rs:
        color_t, depth_t = ('/device_0/sensor_1/Color_0', '/device_0/sensor_0/Depth_0')
        topics = {'color': f'{color_t}/image/data', 'color_info': f'{color_t}/info/camera_info',
                  'depth': f'{depth_t}/image/data', 'depth_info': f'{depth_t}/info/camera_info'}
    else:
        topics = {'color': '/camera/color/image_raw', 'color_info': '/camera/color/camera_info',
                  'depth': '/camera/aligned_depth_to_color/image_raw',
                  'depth_info': '/camera/aligned_depth_to_color/camera_info'}
    rgbd = all(f.get('depth') for f in frames)
    unit_mm = frames[0].get('depth_unit_mm') if rgbd else None

    out = Path(a.out)
    if out.exists():
        out.unlink()
    w = Writer(out)
    w.set_compression(Writer.CompressionFormat.LZ4)
    with w:
        def conn(topic, typ):
            return w.add_connection(topic, typ, typestore=STORE)

        def put(c, t_ns, msg):
            w.write(c, t_ns, STORE.serialize_ros1(msg, msg.__msgtype__))

        c_color = conn(topics['color'], 'sensor_msgs/msg/Image')
        c_cinfo = conn(topics['color_info'], 'sensor_msgs/msg/CameraInfo')
        put(c_cinfo, t0, camera_info(intr, t0, 'color'))
        if rgbd:
            c_depth = conn(topics['depth'], 'sensor_msgs/msg/Image')
            c_dinfo = conn(topics['depth_info'], 'sensor_msgs/msg/CameraInfo')
            dintr = dict(intr)
            if a.depth_half:
                dintr.update(width=intr['width'] // 2, height=intr['height'] // 2,
                             fx=intr['fx'] / 2, fy=intr['fy'] / 2,
                             cx=(intr['cx'] + 0.5) / 2 - 0.5, cy=(intr['cy'] + 0.5) / 2 - 0.5)
            put(c_dinfo, t0, camera_info(dintr, t0, 'depth'))
        if rs:
            c_ver = conn('/file_version', 'std_msgs/msg/UInt32')
            put(c_ver, t0, T['std_msgs/msg/UInt32'](data=3))
            ident = T['geometry_msgs/msg/Transform'](
                translation=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                rotation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
            put(conn(f'{color_t}/tf/0', 'geometry_msgs/msg/Transform'), t0, ident)
            if rgbd:
                # p_depth = T_depth_color · p_color: the depth centre at +offset along colour x
                tf = T['geometry_msgs/msg/Transform'](
                    translation=T['geometry_msgs/msg/Vector3'](
                        x=-a.depth_offset_mm / 1000.0, y=0.0, z=0.0),
                    rotation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
                put(conn(f'{depth_t}/tf/0', 'geometry_msgs/msg/Transform'), t0, tf)
            if rgbd:
                c_unit = conn('/device_0/sensor_0/option/Depth Units/value', 'std_msgs/msg/Float32')
                put(c_unit, t0, T['std_msgs/msg/Float32'](data=np.float32(unit_mm / 1000.0)))
        c_pose = conn(a.pose_topic, 'geometry_msgs/msg/PoseStamped') if a.pose_topic else None

        # the robot at 100 Hz (log or topic), from 0.2 s before to 0.2 s after
        samples = range(t0 - 200_000_000, end + 200_000_000 + 1, 10_000_000)
        log = []
        for t in samples:
            p = robot_pose(t)
            if c_pose is not None:
                x, y, z = (float(v) for v in p[:3, 3] / 1000.0)
                q = quaternion(p[:3, :3])
                pose = T['geometry_msgs/msg/Pose'](
                    position=T['geometry_msgs/msg/Point'](x=x, y=y, z=z),
                    orientation=T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3]))
                put(c_pose, t, T['geometry_msgs/msg/PoseStamped'](header=header(t, 'base'), pose=pose))
            log.append({'type': 'TRANSFORM', 'device': 'T_base_flange', 'timestamp': t / 1e9,
                        'matrix': p.tolist()})

        # the camera stream
        dt = int(round(1e9 / a.fps))
        images, seq = {}, 0
        for t in range(t0 + 50_000_000, end, dt):
            k = station(t)
            if k not in images:
                f = frames[k]
                rgb = np.asarray(PilImage.open(cap / f['rgb']).convert('RGB'))
                dep = np.asarray(PilImage.open(cap / f['depth'])).astype(np.uint16) if rgbd else None
                images = {k: (rgb, dep)}
            rgb, dep = images[k]
            if rs:
                put(c_color, t, image(t, 'color', rgb, 'rgb8', seq))
            else:
                put(c_color, t, image(t, 'color', rgb[:, :, ::-1], 'bgr8', seq))
            if rgbd:
                d = dep if rs else np.round(dep * unit_mm).astype(np.uint16)
                if a.depth_half:
                    # the colour pixel at each half-resolution pixel's centre (same rays)
                    d = dep[1::2, 1::2][:dintr['height'], :dintr['width']]
                if a.depth_offset_mm:
                    d = shifted_depth(dep, intr, a.depth_offset_mm / unit_mm)
                put(c_depth, t + 2_000_000, image(t + 2_000_000, 'depth', d, '16UC1', seq))
            seq += 1
    if a.poses_out:
        Path(a.poses_out).write_text(''.join(json.dumps(e) + '\n' for e in log))


if __name__ == '__main__':
    main()
