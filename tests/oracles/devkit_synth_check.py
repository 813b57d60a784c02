#!/usr/bin/env python3
"""Oracle for momad's synthetic nuScenes world (dataloader/src/synth).

    devkit_synth_check.py <dataroot> <version> [--render DIR]

Loads the generated tree with the official nuscenes-devkit 1.2.0 and checks:
  * NuScenes(version, dataroot) loads; table invariants (one keyframe per sample and channel,
    sample.timestamp == LIDAR_TOP keyframe, prev/next chains per channel, ego z == 0,
    <= 1 attribute, visibility tokens 1..4, the 23 v1.0 category names, JPEG size == width/height);
  * get_sample_data on the 6 cameras and LIDAR_TOP of every sample (boxes visible in cameras);
  * box_velocity: finite for every annotation of a multi-annotation instance, and close to the
    simulated velocity (synth_meta/annotation_velocity.json);
  * num_lidar_pts == points_in_box on the stored .pcd.bin for every annotation (0 mismatches);
  * NuScenesMap for every location: get_map_geom, get_map_mask, get_records_in_radius,
    get_closest_lane, discretize_centerlines (and that discretised lanes end at their arcline end
    pose and chain through the connectivity);
  * NuScenesCanBus: every message of every scene, route aligned with the poses;
  * DetectionEval on the custom split synth_all with the ground truth as predictions: every
    present class AP 1, absent ones 0, mAP = present/10;
  * the share of keyframes (with a full 3 s future) whose VAD command is left/right >= 20 %,
    computed from the LIDAR_TOP keyframe poses.
Prints `RESULT {json}` with the figures, then `ORACLE OK`; on any failure prints every failure and
exits 1.
"""
import json
import math
import os
import sys
import tempfile
import warnings

import numpy as np

warnings.filterwarnings('ignore')
os.environ.setdefault('MPLBACKEND', 'Agg')

from PIL import Image  # noqa: E402
from pyquaternion import Quaternion  # noqa: E402

from nuscenes.can_bus.can_bus_api import NuScenesCanBus  # noqa: E402
from nuscenes.eval.common.config import config_factory  # noqa: E402
from nuscenes.eval.detection.evaluate import DetectionEval  # noqa: E402
from nuscenes.eval.detection.utils import category_to_detection_name  # noqa: E402
from nuscenes.map_expansion.arcline_path_utils import discretize_lane  # noqa: E402
from nuscenes.map_expansion.map_api import NuScenesMap  # noqa: E402
from nuscenes.nuscenes import NuScenes  # noqa: E402
from nuscenes.utils.data_classes import LidarPointCloud  # noqa: E402
from nuscenes.utils.geometry_utils import BoxVisibility, points_in_box, transform_matrix  # noqa: E402

CAMERAS = ['CAM_FRONT', 'CAM_FRONT_RIGHT', 'CAM_FRONT_LEFT', 'CAM_BACK', 'CAM_BACK_LEFT', 'CAM_BACK_RIGHT']
CHANNELS = CAMERAS + ['LIDAR_TOP']
LOCATIONS = ['singapore-onenorth', 'singapore-hollandvillage', 'singapore-queenstown', 'boston-seaport']
CLASSES = ['car', 'truck', 'bus', 'trailer', 'construction_vehicle', 'pedestrian', 'motorcycle', 'bicycle',
           'traffic_cone', 'barrier']
CLASS_RANGE = {'car': 50, 'truck': 50, 'bus': 50, 'trailer': 50, 'construction_vehicle': 50, 'pedestrian': 40,
               'motorcycle': 40, 'bicycle': 40, 'traffic_cone': 30, 'barrier': 30}

failures = []


def fail(msg):
    failures.append(msg)
    print('FAIL:', msg, flush=True)


def quiet(fn):
    import contextlib
    with open(os.devnull, 'w') as dn, contextlib.redirect_stdout(dn):
        return fn()


def lidar2global(nusc, sd_token):
    sd = nusc.get('sample_data', sd_token)
    cs = nusc.get('calibrated_sensor', sd['calibrated_sensor_token'])
    ep = nusc.get('ego_pose', sd['ego_pose_token'])
    return transform_matrix(ep['translation'], Quaternion(ep['rotation'])) @ \
        transform_matrix(cs['translation'], Quaternion(cs['rotation']))


def check_tables(nusc, root, version):
    cats = {c['name'] for c in nusc.category}
    from nuscenes.utils.color_map import get_colormap
    if not cats <= set(get_colormap().keys()) or len(cats) != 23:
        fail(f'category table: {len(cats)} names, outside colormap: {sorted(cats - set(get_colormap().keys()))}')
    if len(nusc.attribute) != 8 or len(nusc.visibility) != 4:
        fail('attribute/visibility table sizes')
    key_per = {}
    for sd in nusc.sample_data:
        if sd['is_key_frame']:
            k = (sd['sample_token'], sd['channel'])
            key_per[k] = key_per.get(k, 0) + 1
        if sd['next'] and nusc.get('sample_data', sd['next'])['prev'] != sd['token']:
            fail(f"sample_data chain broken at {sd['token']}")
        if sd['next'] and nusc.get('sample_data', sd['next'])['timestamp'] <= sd['timestamp']:
            fail(f"sample_data chain not in time order at {sd['token']}")
    for s in nusc.sample:
        for ch in CHANNELS:
            if key_per.get((s['token'], ch), 0) != 1:
                fail(f"sample {s['token']} has {key_per.get((s['token'], ch), 0)} {ch} keyframes")
        lidar = nusc.get('sample_data', s['data']['LIDAR_TOP'])
        if lidar['timestamp'] != s['timestamp']:
            fail(f"sample {s['token']} timestamp != LIDAR_TOP keyframe")
    for ep in nusc.ego_pose:
        if ep['translation'][2] != 0:
            fail(f"ego_pose {ep['token']} z = {ep['translation'][2]}")
    for a in nusc.sample_annotation:
        if len(a['attribute_tokens']) > 1:
            fail(f"annotation {a['token']} has {len(a['attribute_tokens'])} attributes")
        if a['visibility_token'] not in ('1', '2', '3', '4'):
            fail(f"annotation {a['token']} visibility {a['visibility_token']!r}")
    # JPEG sizes match the table (all keyframe images).
    checked = 0
    for sd in nusc.sample_data:
        if sd['sensor_modality'] == 'camera':
            with Image.open(os.path.join(root, sd['filename'])) as im:
                if im.size != (sd['width'], sd['height']) or im.mode != 'RGB':
                    fail(f"{sd['filename']}: {im.size} {im.mode} vs {sd['width']}x{sd['height']}")
            checked += 1
    with open(os.path.join(root, version, 'splits.json')) as f:
        splits = json.load(f)
    names = [s['name'] for s in nusc.scene]
    if sorted(splits['synth_all']) != sorted(names):
        fail('synth_all != all scenes')
    if set(splits['synth_train']) & set(splits['synth_val']) or \
            sorted(splits['synth_train'] + splits['synth_val']) != sorted(names):
        fail('synth_train/synth_val do not partition the scenes')
    return {'images_checked': checked}


def check_sample_data(nusc, root):
    cam_boxes = 0
    lidar_boxes = 0
    for s in nusc.sample:
        for ch in CHANNELS:
            path, boxes, k = nusc.get_sample_data(s['data'][ch], box_vis_level=BoxVisibility.ANY)
            if not os.path.exists(path):
                fail(f'missing file {path}')
            if ch == 'LIDAR_TOP':
                lidar_boxes += len(boxes)
                if len(boxes) != len(s['anns']):
                    fail(f"LIDAR_TOP of {s['token']}: {len(boxes)} boxes vs {len(s['anns'])} anns")
            else:
                cam_boxes += len(boxes)
                if k is None or k.shape != (3, 3):
                    fail(f'{ch} has no intrinsics')
    if cam_boxes == 0:
        fail('no box is visible in any camera')
    return {'camera_visible_boxes': cam_boxes, 'lidar_boxes': lidar_boxes}


def check_velocity(nusc, root):
    with open(os.path.join(root, 'synth_meta', 'annotation_velocity.json')) as f:
        truth = json.load(f)
    errors = []
    nan = 0
    for a in nusc.sample_annotation:
        inst = nusc.get('instance', a['instance_token'])
        if inst['nbr_annotations'] < 2:
            continue
        v = nusc.box_velocity(a['token'])
        if not np.all(np.isfinite(v[:2])):
            nan += 1
            continue
        if a['prev'] and a['next']:
            errors.append(float(np.linalg.norm(v[:2] - np.asarray(truth[a['token']]))))
    if nan:
        fail(f'box_velocity NaN for {nan} annotations of multi-annotation instances')
    e = np.asarray(errors) if errors else np.zeros(1)
    med, p99, worst = float(np.median(e)), float(np.percentile(e, 99)), float(e.max())
    if med > 0.15 or p99 > 1.0:
        fail(f'box_velocity vs simulated velocity: median {med:.3f}, p99 {p99:.3f} m/s')
    return {'velocity_checked': len(errors), 'velocity_err_median': med, 'velocity_err_p99': p99, 'velocity_err_max': worst}


def check_lidar_counts(nusc, root):
    mism = 0
    total = 0
    points = []
    for s in nusc.sample:
        sd_tok = s['data']['LIDAR_TOP']
        sd = nusc.get('sample_data', sd_tok)
        raw = np.fromfile(os.path.join(root, sd['filename']), dtype='<f4')
        if raw.size % 5 != 0 or not np.all(np.isfinite(raw)):
            fail(f"{sd['filename']}: not N x 5 finite float32")
            continue
        points.append(raw.size // 5)
        pc = LidarPointCloud.from_file(os.path.join(root, sd['filename']))
        _, boxes, _ = nusc.get_sample_data(sd_tok)
        by_token = {b.token: b for b in boxes}
        for at in s['anns']:
            a = nusc.get('sample_annotation', at)
            n = int(points_in_box(by_token[at], pc.points[:3]).sum())
            total += 1
            if n != a['num_lidar_pts']:
                mism += 1
                if mism <= 5:
                    fail(f"num_lidar_pts {a['num_lidar_pts']} != points_in_box {n} for {at}")
    if mism:
        fail(f'{mism} of {total} annotations: num_lidar_pts != points_in_box')
    return {'annotations_counted': total, 'num_lidar_pts_mismatch': mism,
            'lidar_points_mean': float(np.mean(points)) if points else 0.0}


def check_maps(nusc, root):
    out = {}
    scene_xy = {}
    for scene in nusc.scene:
        loc = nusc.get('log', scene['log_token'])['location']
        s = nusc.get('sample', scene['first_sample_token'])
        ep = nusc.get('ego_pose', nusc.get('sample_data', s['data']['LIDAR_TOP'])['ego_pose_token'])
        scene_xy.setdefault(loc, []).append((ep['translation'][0], ep['translation'][1]))
    for loc in LOCATIONS:
        nm = NuScenesMap(dataroot=root, map_name=loc)
        lanes = {l['token'] for l in nm.lane} | {l['token'] for l in nm.lane_connector}
        if not lanes:
            fail(f'{loc}: no lanes')
            continue
        if set(nm.arcline_path_3) != lanes or set(nm.connectivity) != lanes:
            fail(f'{loc}: arcline_path_3/connectivity keys differ from lanes + lane connectors')
        for tok, c in nm.connectivity.items():
            for other in c['incoming'] + c['outgoing']:
                if other not in lanes:
                    fail(f'{loc}: connectivity of {tok} names unknown lane {other}')
        # Discretised lanes end at their arcline end pose and start where their successors start.
        worst = 0.0
        for tok in sorted(lanes):
            arcs = nm.arcline_path_3[tok]
            pts = discretize_lane(arcs, 0.5)
            end = arcs[-1]['end_pose']
            worst = max(worst, math.hypot(pts[-1][0] - end[0], pts[-1][1] - end[1]))
            for nxt in nm.connectivity[tok]['outgoing']:
                s0 = nm.arcline_path_3[nxt][0]['start_pose']
                worst = max(worst, math.hypot(s0[0] - end[0], s0[1] - end[1]))
        if worst > 1e-3:
            fail(f'{loc}: discretised lanes miss their end poses by {worst:.4f} m')
        centerlines = nm.discretize_centerlines(1.0)
        if len(centerlines) != len(lanes) or any(len(c) < 2 for c in centerlines):
            fail(f'{loc}: discretize_centerlines gave {len(centerlines)} lines for {len(lanes)} lanes')
        xys = scene_xy.get(loc) or [(nm.lane[0]['exterior_node_tokens'] and nm.get('node', nm.lane[0]['exterior_node_tokens'][0])['x'],
                                     nm.get('node', nm.lane[0]['exterior_node_tokens'][0])['y'])]
        closest_ok = 0
        for x, y in xys:
            patch = (x, y, 60.0, 30.0)
            geoms = nm.get_map_geom(patch, 30.0, ['road_divider', 'lane_divider', 'ped_crossing', 'road_segment', 'lane', 'drivable_area'])
            counts = {name: len(g) for name, g in geoms}
            if counts['drivable_area'] == 0 or counts['road_segment'] == 0:
                fail(f'{loc}: no road around ({x:.1f}, {y:.1f}): {counts}')
            mask = nm.get_map_mask(patch, 30.0, ['drivable_area', 'ped_crossing', 'lane'], (200, 100))
            if mask.shape != (3, 200, 100) or mask[0].sum() == 0:
                fail(f'{loc}: get_map_mask {mask.shape} drivable {mask[0].sum()}')
            rec = nm.get_records_in_radius(x, y, 30.0, ['lane', 'lane_connector', 'ped_crossing', 'walkway', 'stop_line'])
            if not rec['lane'] and not rec['lane_connector']:
                fail(f'{loc}: no lane within 30 m of ({x:.1f}, {y:.1f})')
            lane = nm.get_closest_lane(x, y, radius=5)
            if lane in lanes:
                closest_ok += 1
            else:
                fail(f'{loc}: get_closest_lane({x:.1f}, {y:.1f}) = {lane!r}')
        out[loc] = {'lanes': len(nm.lane), 'lane_connectors': len(nm.lane_connector), 'ped_crossings': len(nm.ped_crossing),
                    'walkways': len(nm.walkway), 'stop_lines': len(nm.stop_line), 'closest_lane_ok': closest_ok}
    return {'maps': out}


def check_can(nusc, root):
    can = NuScenesCanBus(dataroot=root)
    worst_route = 0.0
    for scene in nusc.scene:
        for m in can.can_messages + can.derived_messages:
            msgs = can.get_messages(scene['name'], m, print_warnings=False)
            if len(msgs) == 0:
                fail(f"{scene['name']}: no {m} messages")
        pose = can.get_messages(scene['name'], 'pose', print_warnings=False)
        keys = list(pose[0].keys())
        if keys != sorted(keys):
            fail(f"{scene['name']}: pose keys not sorted: {keys}")
        route, xy = can.get_pose_and_route(scene['name'], print_warnings=False)
        d = np.sqrt(((xy[:, None, :] - route[None, :, :]) ** 2).sum(-1)).min(1).max()
        worst_route = max(worst_route, float(d))
        # The CAN pose at a keyframe equals the LIDAR_TOP ego pose.
        s = nusc.get('sample', scene['first_sample_token'])
        ep = nusc.get('ego_pose', nusc.get('sample_data', s['data']['LIDAR_TOP'])['ego_pose_token'])
        at = [p for p in pose if p['utime'] <= s['timestamp']][-1]
        if abs(at['utime'] - s['timestamp']) < 25000 and np.linalg.norm(np.array(at['pos'][:2]) - np.array(ep['translation'][:2])) > 0.5:
            fail(f"{scene['name']}: CAN pose and ego_pose disagree at the first keyframe")
    if worst_route > 5.0:
        fail(f'route misaligned with poses by {worst_route:.2f} m')
    return {'can_route_max_dist': worst_route}


def check_eval(nusc, root):
    results = {}
    present = set()
    hist = {}
    for s in nusc.sample:
        ep = nusc.get('ego_pose', nusc.get('sample_data', s['data']['LIDAR_TOP'])['ego_pose_token'])
        boxes = []
        for at in s['anns']:
            a = nusc.get('sample_annotation', at)
            name = category_to_detection_name(a['category_name'])
            if name is None or a['num_lidar_pts'] + a['num_radar_pts'] == 0:
                continue
            hist[name] = hist.get(name, 0) + 1
            vel = nusc.box_velocity(at)[:2]
            vel = [0.0, 0.0] if np.any(np.isnan(vel)) else [float(x) for x in vel]
            attr = nusc.get('attribute', a['attribute_tokens'][0])['name'] if a['attribute_tokens'] else ''
            boxes.append({'sample_token': s['token'], 'translation': a['translation'], 'size': a['size'],
                          'rotation': a['rotation'], 'velocity': vel, 'detection_name': name,
                          'detection_score': 0.9, 'attribute_name': attr})
            d = math.hypot(a['translation'][0] - ep['translation'][0], a['translation'][1] - ep['translation'][1])
            if d < CLASS_RANGE[name]:
                present.add(name)
        results[s['token']] = boxes
    tmp = tempfile.mkdtemp(prefix='synth_eval_')
    rp = os.path.join(tmp, 'results.json')
    with open(rp, 'w') as f:
        json.dump({'meta': {'use_camera': True, 'use_lidar': False, 'use_radar': False, 'use_map': False,
                            'use_external': False}, 'results': results}, f)
    ev = quiet(lambda: DetectionEval(nusc, config=config_factory('detection_cvpr_2019'), result_path=rp,
                                     eval_set='synth_all', output_dir=os.path.join(tmp, 'eval'), verbose=False))
    summary = quiet(lambda: ev.main(plot_examples=0, render_curves=False))
    aps = summary['mean_dist_aps']
    for c in CLASSES:
        want = 1.0 if c in present else 0.0
        if abs(aps[c] - want) > 1e-6:
            fail(f'DetectionEval AP[{c}] = {aps[c]:.6f}, expected {want}')
    if abs(summary['mean_ap'] - len(present) / 10) > 1e-6:
        fail(f"mAP {summary['mean_ap']:.6f} != {len(present)}/10")
    return {'mAP': summary['mean_ap'], 'NDS': summary['nd_score'], 'present_classes': sorted(present), 'class_histogram': hist}


def check_commands(nusc):
    hist = {'left': 0, 'right': 0, 'straight': 0}
    for scene in nusc.scene:
        toks = []
        t = scene['first_sample_token']
        while t:
            s = nusc.get('sample', t)
            toks.append(s['data']['LIDAR_TOP'])
            t = s['next']
        mats = [lidar2global(nusc, x) for x in toks]
        for k in range(len(toks) - 6):
            p = np.linalg.inv(mats[k]) @ mats[k + 6][:, 3]
            x = p[0]
            hist['right' if x >= 2.0 else 'left' if x <= -2.0 else 'straight'] += 1
    total = sum(hist.values())
    share = (hist['left'] + hist['right']) / total if total else 0.0
    if total and share < 0.2:
        fail(f'left/right share {share:.3f} < 0.2 ({hist})')
    return {'command_histogram': hist, 'turning_share': share, 'future_keyframes': total}


def render(nusc, root, out_dir):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    s = nusc.sample[len(nusc.sample) // 2]
    for ch in ['CAM_FRONT', 'CAM_BACK', 'LIDAR_TOP']:
        quiet(lambda: nusc.render_sample_data(s['data'][ch], out_path=os.path.join(out_dir, f'{ch}.png'), verbose=False))
        plt.close('all')


def main():
    if len(sys.argv) < 3:
        print(__doc__)
        sys.exit(2)
    root, version = sys.argv[1], sys.argv[2]
    render_dir = sys.argv[sys.argv.index('--render') + 1] if '--render' in sys.argv else None
    nusc = quiet(lambda: NuScenes(version=version, dataroot=root, verbose=True))
    result = {'samples': len(nusc.sample), 'annotations': len(nusc.sample_annotation)}
    for name, fn in [('tables', lambda: check_tables(nusc, root, version)),
                     ('sample_data', lambda: check_sample_data(nusc, root)),
                     ('velocity', lambda: check_velocity(nusc, root)),
                     ('lidar', lambda: check_lidar_counts(nusc, root)),
                     ('maps', lambda: check_maps(nusc, root)),
                     ('can_bus', lambda: check_can(nusc, root)),
                     ('eval', lambda: check_eval(nusc, root)),
                     ('commands', lambda: check_commands(nusc))]:
        try:
            result.update(fn())
        except Exception as e:  # a devkit exception is a failure of the contract
            import traceback
            traceback.print_exc()
            fail(f'{name}: {type(e).__name__}: {e}')
    if render_dir:
        render(nusc, root, render_dir)
    print('RESULT ' + json.dumps(result, sort_keys=True), flush=True)
    if failures:
        print(f'{len(failures)} FAILURES', flush=True)
        sys.exit(1)
    print('ORACLE OK', flush=True)


if __name__ == '__main__':
    main()
