#!/usr/bin/env python3
"""Oracle for momad's online-mapping AP: SparseDrive's `evaluation/map/{vector_eval,AP,distance}.py`
(spec §7.3 "Map"), re-stated with shapely and numpy.

Usage: map_ap_oracle.py IN.json OUT.json

IN.json: {"cases": [{"name": str, "samples": [sample, ...]}, ...]}, a sample being
         {"token": str, "gt": [{"class": c, "points": [[x, y], ...]}, ...],
          "predictions": [{"class": c, "points": [[x, y], ...], "score": s}, ...]}
         with c one of "ped_crossing", "divider", "boundary" (momad's `MapSample` in serde's
         layout).
OUT.json: {"cases": [{"name": str, "mean_ap": v,
           "classes": {c: {"num_gts": n, "num_preds": n, "ap_by_threshold": [v, v, v], "ap": v}},
           "chamfer": [[[d or null per GT] per prediction] per sample]}, ...]}
`chamfer[s][i][j]` is the Chamfer distance of prediction i and GT j of sample s (null when their
classes differ).

Definitions (the reference's):
- every line is resampled to 200 points by `LineString.interpolate` at `linspace(0, length, 200)`;
- Chamfer = (mean over pred points of the distance to the nearest GT point + the same for
  GT -> pred) / 2;
- per sample and class, each prediction is paired with its nearest GT only (first on equal
  distance, `argmin`); in descending score order it is a TP when that distance is <= the threshold
  and the GT is not covered yet, otherwise an FP; a sample without GT of the class makes all its
  predictions FPs;
- per class, all (tp, fp, score) rows of all samples are sorted by descending score,
  recall = cumsum(tp) / max(num_gts, eps), precision = cumsum(tp) / max(cumsum(tp + fp), eps),
  eps = float32 eps, and AP is the area under the precision envelope (mmdet's 'area' mode);
- class AP = mean over 0.5 / 1.0 / 1.5 m; mAP = mean over the three classes.
Equal scores: the reference sorts with numpy's default (unstable) argsort, so its order among
ties is unspecified; this oracle fixes it to the stable order (sample order, then list order),
which is the order momad documents. Distances are exact float64 (the reference's torch.cdist
takes a matrix-product shortcut that can move a distance lying exactly on a threshold by a
rounding error either way).
"""

import json
import sys

import numpy as np
import shapely

CLASSES = ["ped_crossing", "divider", "boundary"]
THRESHOLDS = [0.5, 1.0, 1.5]
INTERP_NUM = 200
EPS = float(np.finfo(np.float32).eps)


def resample(points):
    line = shapely.LineString(np.asarray(points, dtype=np.float64))
    along = np.linspace(0.0, line.length, INTERP_NUM)
    return shapely.get_coordinates(shapely.line_interpolate_point(line, along))


def chamfer(a, b):
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=-1))
    return 0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean())


def match(pred_lines, scores, gt_lines):
    """Per threshold, the TP flags of one sample's predictions of one class (input order)."""
    n = len(pred_lines)
    if n == 0 or not gt_lines:
        return [np.zeros(n, dtype=bool) for _ in THRESHOLDS]
    dist = np.array([[chamfer(p, g) for g in gt_lines] for p in pred_lines])
    nearest = dist.argmin(axis=1)
    nearest_dist = dist[np.arange(n), nearest]
    order = np.argsort(-np.asarray(scores), kind="stable")
    flags = []
    for thr in THRESHOLDS:
        covered = np.zeros(len(gt_lines), dtype=bool)
        tp = np.zeros(n, dtype=bool)
        for i in order:
            if nearest_dist[i] <= thr and not covered[nearest[i]]:
                covered[nearest[i]] = True
                tp[i] = True
        flags.append(tp)
    return flags


def area_ap(recall, precision):
    rec = np.concatenate([[0.0], recall, [1.0]])
    prec = np.concatenate([[0.0], precision, [0.0]])
    envelope = np.maximum.accumulate(prec[::-1])[::-1]
    step = np.flatnonzero(rec[1:] != rec[:-1])
    return float(np.sum((rec[step + 1] - rec[step]) * envelope[step + 1]))


def evaluate(samples):
    lines = [
        (
            [(g["class"], resample(g["points"])) for g in s["gt"]],
            [(p["class"], resample(p["points"]), p["score"]) for p in s["predictions"]],
        )
        for s in samples
    ]
    classes = {}
    for cls in CLASSES:
        flags_by_thr = [[] for _ in THRESHOLDS]
        scores = []
        num_gts = 0
        for gts, preds in lines:
            g = [line for c, line in gts if c == cls]
            p = [(line, score) for c, line, score in preds if c == cls]
            num_gts += len(g)
            scores.extend(score for _, score in p)
            for t, tp in enumerate(match([line for line, _ in p], [score for _, score in p], g)):
                flags_by_thr[t].append(tp)
        order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
        aps = []
        for flags in flags_by_thr:
            tp = np.concatenate(flags).astype(np.float64)[order] if scores else np.zeros(0)
            ctp, cfp = np.cumsum(tp), np.cumsum(1.0 - tp)
            aps.append(area_ap(ctp / max(num_gts, EPS), ctp / np.maximum(ctp + cfp, EPS)))
        classes[cls] = {
            "num_gts": num_gts,
            "num_preds": len(scores),
            "ap_by_threshold": aps,
            "ap": float(np.mean(aps)),
        }
    chamfer_table = [
        [[chamfer(pl, gl) if pc == gc else None for gc, gl in gts] for pc, pl, _ in preds]
        for gts, preds in lines
    ]
    return {
        "mean_ap": float(np.mean([classes[c]["ap"] for c in CLASSES])),
        "classes": classes,
        "chamfer": chamfer_table,
    }


def main() -> int:
    with open(sys.argv[1]) as f:
        data = json.load(f)
    out = {"cases": [{"name": c["name"], **evaluate(c["samples"])} for c in data["cases"]]}
    with open(sys.argv[2], "w") as f:
        json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
