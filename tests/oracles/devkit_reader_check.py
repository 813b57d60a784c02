#!/usr/bin/env python3
"""Oracle for momad's nuScenes reader and sample assembly.

    devkit_reader_check.py <dataroot> <version> <our_samples.json>

Loads the tree with nuscenes-devkit (NuScenes, PredictHelper, NuScenesCanBus, NuScenesMap) and
recomputes every sample the way SparseDrive's `tools/data_converter/nuscenes_converter.py` does
(restated here because the original needs mmcv): get_sample_data boxes, obtain_sensor2top and
lidar2img, box_velocity rotated into the lidar frame, PredictHelper agent futures, ego futures from
the LIDAR_TOP keyframe poses, the VAD command rule, get_ego_status (zeros on a CAN bus error) and
the MapTR/VAD vectorised map recipe (on Shapely 2). Compares with <our_samples.json> (written by
dataloader/tests/reader_devkit.rs) and prints "ORACLE OK", or every mismatch and exits 1.
"""
import json
import sys
import warnings

import numpy as np
from pyquaternion import Quaternion
from shapely import affinity, ops
from shapely.geometry import LinearRing, LineString, MultiLineString, MultiPolygon, box

from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.eval.common.utils import quaternion_yaw
from nuscenes.map_expansion.map_api import NuScenesMap, NuScenesMapExplorer
from nuscenes.nuscenes import NuScenes
from nuscenes.prediction import PredictHelper, convert_local_coords_to_global
from nuscenes.utils.geometry_utils import transform_matrix

CAMERAS = ['CAM_FRONT', 'CAM_FRONT_RIGHT', 'CAM_FRONT_LEFT', 'CAM_BACK', 'CAM_BACK_LEFT', 'CAM_BACK_RIGHT']
NAME_MAPPING = {
    'movable_object.barrier': 'barrier', 'vehicle.bicycle': 'bicycle', 'vehicle.bus.bendy': 'bus',
    'vehicle.bus.rigid': 'bus', 'vehicle.car': 'car', 'vehicle.construction': 'construction_vehicle',
    'vehicle.motorcycle': 'motorcycle', 'human.pedestrian.adult': 'pedestrian', 'human.pedestrian.child': 'pedestrian',
    'human.pedestrian.construction_worker': 'pedestrian', 'human.pedestrian.police_officer': 'pedestrian',
    'movable_object.trafficcone': 'traffic_cone', 'vehicle.trailer': 'trailer', 'vehicle.truck': 'truck',
}
FUT_TS = 12
EGO_FUT_TS = 12
TOL = 1e-5

failures = []


def fail(msg):
    failures.append(msg)


def close(a, b, tol, what):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        fail(f'{what}: shape {a.shape} vs {b.shape}')
        return False
    if not np.all(np.isfinite(a) == np.isfinite(b)) or not np.allclose(a[np.isfinite(a)], b[np.isfinite(b)], atol=tol, rtol=0):
        fail(f'{what}: ours {a.tolist()} vs devkit {b.tolist()}')
        return False
    return True


def locate_message(utimes, utime):
    i = np.searchsorted(utimes, utime)
    if i == len(utimes) or (i > 0 and utime - utimes[i - 1] < utimes[i] - utime):
        i -= 1
    return i


def get_ego_status(nusc, can, sample):
    ego_status = []
    scene = nusc.get('scene', sample['scene_token'])
    try:
        pose_msgs = can.get_messages(scene['name'], 'pose')
        steer_msgs = can.get_messages(scene['name'], 'steeranglefeedback')
        pose = pose_msgs[locate_message([m['utime'] for m in pose_msgs], sample['timestamp'])]
        steer = steer_msgs[locate_message([m['utime'] for m in steer_msgs], sample['timestamp'])]
        ego_status.extend(pose['accel'])
        ego_status.extend(pose['rotation_rate'])
        ego_status.extend(pose['vel'])
        ego_status.append(steer['value'])
    except Exception:
        ego_status = [0] * 10
    return np.array(ego_status, dtype=np.float32)


def get_global_sensor_pose(rec, nusc):
    sd = nusc.get('sample_data', rec['data']['LIDAR_TOP'])
    pose = nusc.get('ego_pose', sd['ego_pose_token'])
    cs = nusc.get('calibrated_sensor', sd['calibrated_sensor_token'])
    return transform_matrix(pose['translation'], Quaternion(pose['rotation'])) @ \
        transform_matrix(cs['translation'], Quaternion(cs['rotation']))


def obtain_sensor2top(nusc, token, l2e_t, l2e_r_mat, e2g_t, e2g_r_mat):
    sd = nusc.get('sample_data', token)
    cs = nusc.get('calibrated_sensor', sd['calibrated_sensor_token'])
    pose = nusc.get('ego_pose', sd['ego_pose_token'])
    l2e_r_s_mat = Quaternion(cs['rotation']).rotation_matrix
    e2g_r_s_mat = Quaternion(pose['rotation']).rotation_matrix
    l2e_t_s = np.array(cs['translation'])
    e2g_t_s = np.array(pose['translation'])
    R = (l2e_r_s_mat.T @ e2g_r_s_mat.T) @ (np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T)
    T = (l2e_t_s @ e2g_r_s_mat.T + e2g_t_s) @ (np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T)
    T -= e2g_t @ (np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T) + l2e_t @ np.linalg.inv(l2e_r_mat).T
    return R.T, T, transform_matrix(pose['translation'], Quaternion(pose['rotation']))


# ------------------------------------------------------------------ map (MapTR / VAD recipe)

def vectorize_map(nmap, explorer, lidar2global, patch_size=(60.0, 30.0), margin=0.2):
    x, y = lidar2global[0, 3], lidar2global[1, 3]
    angle = quaternion_yaw(Quaternion(matrix=lidar2global, atol=1e-6)) / np.pi * 180
    patch_box = (x, y, patch_size[0], patch_size[1])
    patch = explorer.get_patch_coord(patch_box, angle)

    def to_local(g):
        g = affinity.rotate(g, -angle, origin=(x, y), use_radians=False)
        return affinity.affine_transform(g, [1.0, 0.0, 0.0, 1.0, -x, -y])

    def lines_of(g):
        if g.is_empty:
            return []
        if g.geom_type == 'LineString':
            return [g]
        if g.geom_type == 'MultiLineString':
            return list(g.geoms)
        return [p for p in getattr(g, 'geoms', []) if p.geom_type == 'LineString']

    out = {'divider': [], 'ped_crossing': [], 'boundary': []}
    for layer in ['road_divider', 'lane_divider']:
        for rec in getattr(nmap, layer):
            line = nmap.extract_line(rec['line_token'])
            if line.is_empty:
                continue
            new = line.intersection(patch)
            if not new.is_empty:
                out['divider'] += lines_of(to_local(new))

    def polys(layers):
        res = []
        for layer in layers:
            for rec in getattr(nmap, layer):
                poly = nmap.extract_polygon(rec['polygon_token'])
                if poly.is_valid:
                    new = poly.intersection(patch)
                    if not new.is_empty:
                        new = to_local(new)
                        res.append(new if new.geom_type == 'MultiPolygon' else MultiPolygon([new]))
        return res

    def rings(geoms, grow):
        if not geoms:
            return []
        union = ops.unary_union(geoms)
        if union.geom_type != 'MultiPolygon':
            union = MultiPolygon([union])
        hw, hh = patch_size[1] / 2, patch_size[0] / 2
        local = box(-hw - grow, -hh - grow, hw + grow, hh + grow)
        res = []
        for poly in union.geoms:
            ext = poly.exterior
            if ext.is_ccw:
                ext = LinearRing(list(ext.coords)[::-1])
            todo = [ext]
            for inter in poly.interiors:
                if not inter.is_ccw:
                    inter = LinearRing(list(inter.coords)[::-1])
                todo.append(inter)
            for ring in todo:
                lines = ring.intersection(local)
                if isinstance(lines, MultiLineString):
                    lines = ops.linemerge(lines)
                res += lines_of(lines)
        return res

    out['ped_crossing'] = rings(polys(['ped_crossing']), margin)
    out['boundary'] = rings(polys(['road_segment', 'lane']), -margin)
    return out


def compare_map(ours, theirs, what):
    for cls in ['ped_crossing', 'divider', 'boundary']:
        mine = [e for e in ours if e['class'] == cls]
        ref = list(theirs[cls])
        if len(mine) != len(ref):
            fail(f'{what} {cls}: {len(mine)} elements vs devkit {len(ref)}: ours {[e["points"] for e in mine]} '
                 f'devkit {[list(r.coords) for r in ref]}')
            continue
        used = set()
        for e in mine:
            pts = np.array(e['points'], dtype=float)
            line = LineString(pts)
            match = None
            for j, r in enumerate(ref):
                if j in used:
                    continue
                with warnings.catch_warnings():
                    # GEOS' densify-free Hausdorff warns on collinear segments; the result is finite.
                    warnings.simplefilter('ignore', RuntimeWarning)
                    d = line.hausdorff_distance(r)
                if not np.isfinite(d) or d > 1e-3:
                    continue
                rc = np.array(r.coords)
                closed_r = r.is_closed
                if closed_r != e['closed']:
                    continue
                if closed_r:
                    same_dir = LinearRing(pts).is_ccw == LinearRing(rc).is_ccw
                else:
                    same_dir = np.allclose(pts[0], rc[0], atol=1e-3) and np.allclose(pts[-1], rc[-1], atol=1e-3)
                if same_dir:
                    match = j
                    break
            if match is None:
                fail(f'{what} {cls}: no devkit element matches ours {e["points"]} (closed={e["closed"]}); '
                     f'devkit {[list(r.coords) for r in ref]}')
            else:
                used.add(match)


# ------------------------------------------------------------------ main

def main():
    root, version, ours_path = sys.argv[1:4]
    nusc = NuScenes(version=version, dataroot=root, verbose=False)
    can = NuScenesCanBus(dataroot=root)
    helper = PredictHelper(nusc)
    with open(ours_path) as f:
        ours = json.load(f)
    locations = sorted({l['location'] for l in nusc.log})
    maps = {loc: NuScenesMap(dataroot=root, map_name=loc) for loc in locations}
    explorers = {loc: NuScenesMapExplorer(m) for loc, m in maps.items()}

    tokens = {s['token'] for s in nusc.sample}
    if set(ours) != tokens:
        fail(f'sample sets differ: only ours {sorted(set(ours) - tokens)}, only devkit {sorted(tokens - set(ours))}')

    n_boxes = n_maps = 0
    for sample in nusc.sample:
        tok = sample['token']
        if tok not in ours:
            continue
        o = ours[tok]
        scene = nusc.get('scene', sample['scene_token'])
        loc = nusc.get('log', scene['log_token'])['location']
        lidar_token = sample['data']['LIDAR_TOP']
        sd_rec = nusc.get('sample_data', lidar_token)
        cs_record = nusc.get('calibrated_sensor', sd_rec['calibrated_sensor_token'])
        pose_record = nusc.get('ego_pose', sd_rec['ego_pose_token'])
        _, boxes, _ = nusc.get_sample_data(lidar_token)
        if o['lidar_token'] != lidar_token or o['lidar_filename'] != sd_rec['filename']:
            fail(f'{tok}: lidar keyframe {o["lidar_token"]} vs {lidar_token}')
        if o['scene_name'] != scene['name']:
            fail(f'{tok}: scene {o["scene_name"]} vs {scene["name"]}')

        l2e_r_mat = Quaternion(cs_record['rotation']).rotation_matrix
        e2g_r_mat = Quaternion(pose_record['rotation']).rotation_matrix
        l2e_t = np.array(cs_record['translation'])
        e2g_t = np.array(pose_record['translation'])
        lidar2ego = transform_matrix(cs_record['translation'], Quaternion(cs_record['rotation']))
        ego2global = transform_matrix(pose_record['translation'], Quaternion(pose_record['rotation']))
        close(o['lidar2ego'], lidar2ego, 1e-9, f'{tok} lidar2ego')
        close(o['ego2global'], ego2global, 1e-9, f'{tok} ego2global')

        # cameras (SparseDrive converter + dataset lidar2img)
        if [c['channel'] for c in o['cameras']] != CAMERAS:
            fail(f'{tok}: camera order {[c["channel"] for c in o["cameras"]]}')
        for cam, oc in zip(CAMERAS, o['cameras']):
            cam_token = sample['data'][cam]
            _, _, cam_intrinsic = nusc.get_sample_data(cam_token)
            s2l_r, s2l_t, cam_e2g = obtain_sensor2top(nusc, cam_token, l2e_t, l2e_r_mat, e2g_t, e2g_r_mat)
            lidar2cam_r = np.linalg.inv(s2l_r)
            lidar2cam_t = s2l_t @ lidar2cam_r.T
            lidar2cam_rt = np.eye(4)
            lidar2cam_rt[:3, :3] = lidar2cam_r.T
            lidar2cam_rt[3, :3] = -lidar2cam_t
            viewpad = np.eye(4)
            viewpad[:3, :3] = cam_intrinsic
            lidar2img = viewpad @ lidar2cam_rt.T
            sd_cam = nusc.get('sample_data', cam_token)
            if oc['token'] != cam_token or oc['filename'] != sd_cam['filename']:
                fail(f'{tok} {cam}: token {oc["token"]} vs {cam_token}')
            if (oc['width'], oc['height']) != (sd_cam['width'], sd_cam['height']):
                fail(f'{tok} {cam}: size')
            close(oc['intrinsic'], cam_intrinsic, 1e-12, f'{tok} {cam} intrinsic')
            close(oc['lidar2cam'], lidar2cam_rt.T, 1e-9, f'{tok} {cam} lidar2cam')
            close(oc['ego2global'], cam_e2g, 1e-9, f'{tok} {cam} ego2global')
            scale = np.abs(lidar2img).max()
            close(np.array(oc['lidar2img']) / scale, lidar2img / scale, TOL, f'{tok} {cam} lidar2img')

        # boxes
        annotations = [nusc.get('sample_annotation', t) for t in sample['anns']]
        valid = [(a['num_lidar_pts'] + a['num_radar_pts']) > 0 for a in annotations]
        velocity = np.array([nusc.box_velocity(t)[:2] for t in sample['anns']]).reshape(-1, 2)
        global_velocity = velocity.copy()
        for i in range(len(boxes)):
            velo = np.array([*velocity[i], 0.0])
            velo = velo @ np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T
            velocity[i] = velo[:2]
        expected = [i for i in range(len(annotations)) if valid[i]]
        if [b['annotation_token'] for b in o['boxes']] != [annotations[i]['token'] for i in expected]:
            fail(f'{tok}: box set {[b["annotation_token"] for b in o["boxes"]]} vs '
                 f'{[annotations[i]["token"] for i in expected]}')
            continue
        for ob, i in zip(o['boxes'], expected):
            a, b = annotations[i], boxes[i]
            what = f'{tok} box {a["token"]}'
            n_boxes += 1
            if ob['instance_token'] != a['instance_token'] or ob['category'] != b.name:
                fail(f'{what}: instance/category {ob["instance_token"]} {ob["category"]}')
            if ob['label'] != NAME_MAPPING.get(b.name):
                fail(f'{what}: label {ob["label"]} vs {NAME_MAPPING.get(b.name)}')
            attr = nusc.get('attribute', a['attribute_tokens'][0])['name'] if a['attribute_tokens'] else None
            if ob['attribute'] != attr:
                fail(f'{what}: attribute {ob["attribute"]} vs {attr}')
            close(ob['center'], b.center, 1e-9, f'{what} center')
            close(ob['size_lwh'], np.array(b.wlh)[[1, 0, 2]], TOL, f'{what} size')
            yaw = b.orientation.yaw_pitch_roll[0]
            dyaw = (ob['yaw'] - yaw + np.pi) % (2 * np.pi) - np.pi
            if abs(dyaw) > TOL:
                fail(f'{what}: yaw {ob["yaw"]} vs {yaw}')
            if ob['velocity'] is None:
                if not np.all(np.isnan(velocity[i])):
                    fail(f'{what}: velocity None vs {velocity[i]}')
            else:
                close(ob['velocity'], velocity[i], TOL, f'{what} velocity')
            if ob['global_velocity'] is None:
                if not np.all(np.isnan(global_velocity[i])):
                    fail(f'{what}: global velocity None vs {global_velocity[i]}')
            else:
                close(ob['global_velocity'], global_velocity[i], 1e-9, f'{what} global velocity')
            # SparseDrive agent futures
            fut = np.zeros((FUT_TS, 2))
            mask = np.zeros(FUT_TS)
            local = helper.get_future_for_agent(a['instance_token'], tok, seconds=FUT_TS / 2, in_agent_frame=True)
            if local.shape[0] > 0:
                rot = Quaternion(matrix=b.rotation_matrix)
                scene_xy = convert_local_coords_to_global(local, b.center, rot)
                n = scene_xy.shape[0]
                fut[0] = scene_xy[0] - b.center[:2]
                fut[1:n] = scene_xy[1:] - scene_xy[:-1]
                mask[:n] = 1
            close(ob['future'], fut, TOL, f'{what} future')
            if list(map(int, ob['future_mask'])) != list(map(int, mask)):
                fail(f'{what}: future mask {ob["future_mask"]} vs {mask.tolist()}')

        # ego future and commands (SparseDrive, 12 steps; the 3 s command reads step 6)
        ego_fut = np.zeros((EGO_FUT_TS + 1, 3))
        ego_mask = np.zeros(EGO_FUT_TS + 1)
        cur = sample
        for i in range(EGO_FUT_TS + 1):
            ego_fut[i] = get_global_sensor_pose(cur, nusc)[:3, 3]
            ego_mask[i] = 1
            if cur['next'] == '':
                ego_fut[i + 1:] = ego_fut[i]
                break
            cur = nusc.get('sample', cur['next'])
        ego_fut = ego_fut - np.array(pose_record['translation'])
        ego_fut = (Quaternion(pose_record['rotation']).inverse.rotation_matrix @ ego_fut.T).T
        ego_fut = ego_fut - np.array(cs_record['translation'])
        ego_fut = (Quaternion(cs_record['rotation']).inverse.rotation_matrix @ ego_fut.T).T

        def command(x):
            return 'right' if x >= 2 else ('left' if x <= -2 else 'straight')

        if o['command'] != command(ego_fut[6][0]) or o['command_6s'] != command(ego_fut[12][0]):
            fail(f'{tok}: commands {o["command"]}/{o["command_6s"]} vs {command(ego_fut[6][0])}/{command(ego_fut[12][0])}')
        offsets = (ego_fut[1:] - ego_fut[:-1])[:, :2]
        close(o['ego_future'], offsets, TOL, f'{tok} ego future')
        if list(map(int, o['ego_future_mask'])) != list(map(int, ego_mask[1:])):
            fail(f'{tok}: ego mask {o["ego_future_mask"]} vs {ego_mask[1:].tolist()}')

        close(o['ego_status'], get_ego_status(nusc, can, sample), 1e-6, f'{tok} ego status')

        # frame index
        first = nusc.get('sample', scene['first_sample_token'])
        k, cur = 0, first
        while cur['token'] != tok:
            cur = nusc.get('sample', cur['next'])
            k += 1
        if o['frame_index'] != k or o['scene_len'] != scene['nbr_samples']:
            fail(f'{tok}: frame {o["frame_index"]}/{o["scene_len"]} vs {k}/{scene["nbr_samples"]}')

        ref_map = vectorize_map(maps[loc], explorers[loc], ego2global @ lidar2ego)
        compare_map(o['map'], ref_map, f'{tok} map')
        n_maps += sum(len(v) for v in ref_map.values())

    if failures:
        print(f'{len(failures)} MISMATCHES')
        for m in failures[:200]:
            print(' -', m)
        sys.exit(1)
    print(f'ORACLE OK: {len(ours)} samples, {n_boxes} boxes, {n_maps} map elements agree with nuscenes-devkit')


if __name__ == '__main__':
    main()
