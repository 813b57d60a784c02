#!/usr/bin/env python3
"""Oracle for momad's motion metrics: SparseDrive's UniAD-style `evaluation/motion/
{motion_eval_uniad,motion_utils}.py` (spec §7.3 "Motion"), re-stated with numpy on top of the
nuScenes devkit pieces the reference itself calls (`detection_cvpr_2019`, `cummean`, `calc_tp`).

Usage: motion_metrics_oracle.py IN.json OUT.json

IN.json: {"cases": [{"name": str, "samples": [sample, ...]}, ...]}, a sample being
         {"token": str, "ego_translation": [x, y, z],
          "gt": [{"class": c, "translation": [x, y, z], "num_pts": n, "future": [[x, y], ...]}],
          "predictions": [{"class": c, "translation": [x, y, z], "score": s,
                           "modes": [[[x, y] per step] per mode]}]}
         with c a nuScenes detection name (momad's `MotionSample` as serde writes it).
OUT.json: {"cases": [{"name": str, "classes": {"car" | "pedestrian": {"num_gt", "num_pred",
           "num_tp", "min_ade", "min_fde", "miss_rate", "epa"}},
           "matches": [{"class", "min_ade", "min_fde", "miss", "best_ade_mode", "best_fde_mode",
                        "best_max_mode"}]}]}
`matches` lists the raw per-match errors (score order, car first), for the test's own checks.

Definitions (the reference's):
- classes: car, truck, construction_vehicle, bus, trailer, motorcycle, bicycle -> "car";
  pedestrian -> "pedestrian"; traffic_cone, barrier -> "barrier" (not evaluated);
- predictions with score >= 0.2; boxes kept when their xy distance to the ego is < the
  detection_cvpr_2019 range of the mapped name, GT also only with num_pts != 0;
- greedy matching per class in descending score order (ties: the later index first, as the
  devkit's `sorted(...)[::-1]`): the closest untaken GT of the sample (first on equal distance),
  a match when the xy centre distance is < 2 m;
- per match, over the GT's valid steps V (the length of its future):
  minADE = min over modes of mean_t err, minFDE = min over modes of err[V-1],
  MR = [min over modes of max_t err > 2 m], each minimum taken on its own; V = 0 gives 0, 0, 0;
- the three errors go through the devkit TP reduction (cumulative mean in score order,
  re-sampled on the 101-point recall grid through the confidence, `calc_tp` with min_recall 0.1);
- EPA = (# trajectory matches - 0.5 * # FP of the matching above) / # GT, a trajectory match
  being a second greedy pass where the closest untaken GT is taken only when its centre
  distance is < 2 m and the min-over-modes error at its last valid step (at most 12) is < 2 m.
Where the reference crashes (a class without GT, or with GT but no match) this oracle returns
the devkit's no-prediction TP errors (1.0) and EPA by the formula, 0 without GT; momad does the
same.
"""

import contextlib
import io
import json
import sys

import numpy as np

with contextlib.redirect_stdout(io.StringIO()):
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.common.utils import cummean
    from nuscenes.eval.detection.algo import calc_tp

MOTION_NAME = {
    "car": "car",
    "truck": "car",
    "construction_vehicle": "car",
    "bus": "car",
    "trailer": "car",
    "motorcycle": "car",
    "bicycle": "car",
    "pedestrian": "pedestrian",
    "traffic_cone": "barrier",
    "barrier": "barrier",
}
CLASSES = ["car", "pedestrian"]
SCORE_THRESHOLD = 0.2
MATCH_DISTANCE = 2.0
MISS_THRESHOLD = 2.0
EPA_FDE_THRESHOLD = 2.0
EPA_FINAL_STEP = 12
NELEM = 101
CFG = config_factory("detection_cvpr_2019")
TP_METRICS = ["min_ade", "min_fde", "miss_rate"]


class Curve:
    """What `calc_tp` reads of the reference's `MotionMetricData`."""

    def __init__(self, confidence, errors):
        self.confidence = confidence
        for name, values in errors.items():
            setattr(self, name, values)

    @property
    def max_recall_ind(self):
        non_zero = np.nonzero(self.confidence)[0]
        return int(non_zero[-1]) if len(non_zero) else 0

    @classmethod
    def no_predictions(cls):
        return cls(np.zeros(NELEM), {m: np.ones(NELEM) for m in TP_METRICS})


def xy_dist(a, b):
    return float(np.linalg.norm(np.asarray(a[:2], dtype=np.float64) - np.asarray(b[:2])))


def mode_errors(gt, pred):
    """(modes, V) step errors over the GT's valid steps."""
    future = np.asarray(gt["future"], dtype=np.float64).reshape(-1, 2)
    modes = np.asarray(pred["modes"], dtype=np.float64)
    return np.linalg.norm(modes[:, : len(future)] - future[None], axis=2)


def prediction_metrics(gt, pred):
    err = mode_errors(gt, pred)
    if err.shape[1] == 0:
        return 0.0, 0.0, 0.0, None
    ade, fde, worst = err.mean(axis=1), err[:, -1], err.max(axis=1)
    best = (int(ade.argmin()), int(fde.argmin()), int(worst.argmin()))
    return float(ade.min()), float(fde.min()), float(worst.min() > MISS_THRESHOLD), best


def trajectory_fde(gt, pred):
    err = mode_errors(gt, pred)
    last = min(err.shape[1], EPA_FINAL_STEP)
    return float(err[:, last - 1].min()) if last > 0 else np.inf


def filtered(samples):
    """Per sample: (GT, predictions) after the score, range and point filters, with mapped names."""
    out = []
    for s in samples:
        ego = s["ego_translation"]

        def keep(box):
            return xy_dist(box["translation"], ego) < CFG.class_range[MOTION_NAME[box["class"]]]

        gts = [g for g in s["gt"] if keep(g) and g["num_pts"] != 0]
        preds = [p for p in s["predictions"] if p["score"] >= SCORE_THRESHOLD and keep(p)]
        out.append((gts, preds))
    return out


def greedy(preds, gts, order, accept):
    """The devkit's greedy matching; `accept(gt, pred, centre_distance)` decides a match.
    Returns the matched (sample, gt index) or None per position of `order`."""
    taken = set()
    result = []
    for i in order:
        si, pred = preds[i]
        best, best_dist = None, np.inf
        for gi, gt in enumerate(gts[si]):
            if (si, gi) in taken:
                continue
            d = xy_dist(gt["translation"], pred["translation"])
            if d < best_dist:
                best, best_dist = gi, d
        if best is not None and accept(gts[si][best], pred, best_dist):
            taken.add((si, best))
            result.append((si, best))
        else:
            result.append(None)
    return result


def evaluate_class(boxes, cls, matches_out):
    gts = [[g for g in sample_gts if MOTION_NAME[g["class"]] == cls] for sample_gts, _ in boxes]
    preds = [
        (si, p) for si, (_, ps) in enumerate(boxes) for p in ps if MOTION_NAME[p["class"]] == cls
    ]
    npos = sum(len(g) for g in gts)
    confs = [p["score"] for _, p in preds]
    order = [i for (_, i) in sorted((v, i) for (i, v) in enumerate(confs))][::-1]

    matched = greedy(preds, gts, order, lambda g, p, d: d < MATCH_DISTANCE)
    tp = np.array([m is not None for m in matched], dtype=np.float64)
    conf = np.array([confs[i] for i in order], dtype=np.float64)
    match_conf, errors = [], {m: [] for m in TP_METRICS}
    for i, m in zip(order, matched):
        if m is None:
            continue
        si, gi = m
        ade, fde, miss, best = prediction_metrics(gts[si][gi], preds[i][1])
        match_conf.append(confs[i])
        for name, value in zip(TP_METRICS, (ade, fde, miss)):
            errors[name].append(value)
        matches_out.append(
            {
                "class": cls,
                "min_ade": ade,
                "min_fde": fde,
                "miss": miss,
                "best_ade_mode": best and best[0],
                "best_fde_mode": best and best[1],
                "best_max_mode": best and best[2],
            }
        )
    num_tp = int(tp.sum())
    num_fp = len(order) - num_tp

    if npos == 0 or num_tp == 0:
        curve = Curve.no_predictions()
    else:
        ctp, cfp = np.cumsum(tp), np.cumsum(1.0 - tp)
        rec = ctp / float(npos)
        grid = np.linspace(0.0, 1.0, NELEM)
        conf_grid = np.interp(grid, rec, conf, right=0)
        mc = np.array(match_conf)
        curve = Curve(
            conf_grid,
            {
                name: np.interp(conf_grid[::-1], mc[::-1], cummean(np.array(v))[::-1])[::-1]
                for name, v in errors.items()
            },
        )

    traj = greedy(
        preds,
        gts,
        order,
        lambda g, p, d: d < MATCH_DISTANCE and trajectory_fde(g, p) < EPA_FDE_THRESHOLD,
    )
    traj_matched = sum(m is not None for m in traj)
    epa = (traj_matched - 0.5 * num_fp) / npos if npos else 0.0

    result = {"num_gt": npos, "num_pred": len(preds), "num_tp": num_tp, "epa": float(epa)}
    for name, key in zip(TP_METRICS, ["min_ade", "min_fde", "miss_rate"]):
        result[key] = float(calc_tp(curve, CFG.min_recall, name))
    return result


def evaluate(samples):
    boxes = filtered(samples)
    matches = []
    classes = {cls: evaluate_class(boxes, cls, matches) for cls in CLASSES}
    return {"classes": classes, "matches": matches}


def main() -> int:
    with open(sys.argv[1]) as f:
        data = json.load(f)
    out = {"cases": [{"name": c["name"], **evaluate(c["samples"])} for c in data["cases"]]}
    with open(sys.argv[2], "w") as f:
        json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
