#!/usr/bin/env python3
"""Oracle for momad's detection metrics: runs the official nuScenes devkit detection evaluation
(`detection_cvpr_2019`) on one or more result JSON files and writes the summaries as JSON.

Usage:
    devkit_detection_eval.py --dataroot DIR --version v1.0-x --eval-set SPLIT --out OUT.json \
        --work-dir DIR RESULTS.json [RESULTS.json ...]

The NuScenes tables are loaded once. For every result file the output holds
`{"mean_ap", "nd_score", "tp_errors": {metric: v}, "label_aps": {class: {"0.5": ap, ...}},
"label_tp_errors": {class: {metric: v}}, "mean_dist_aps": {class: v}}`, with NaN written as null.
Requires nuscenes-devkit 1.2.0 (custom splits come from <dataroot>/<version>/splits.json).
"""

import argparse
import contextlib
import io
import json
import math
import os
import sys


def clean(value):
    """Replace NaN by None recursively and make dict keys strings."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataroot", required=True)
    parser.add_argument("--version", required=True)
    parser.add_argument("--eval-set", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--work-dir", required=True)
    parser.add_argument("results", nargs="+")
    args = parser.parse_args()

    from nuscenes import NuScenes
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval

    with contextlib.redirect_stdout(io.StringIO()):
        nusc = NuScenes(version=args.version, dataroot=args.dataroot, verbose=False)
    summaries = []
    for i, path in enumerate(args.results):
        out_dir = os.path.join(args.work_dir, "eval_%d" % i)
        cfg = config_factory("detection_cvpr_2019")
        with contextlib.redirect_stdout(io.StringIO()):
            ev = DetectionEval(nusc, config=cfg, result_path=path, eval_set=args.eval_set,
                               output_dir=out_dir, verbose=False)
            summary = ev.main(plot_examples=0, render_curves=False)
        summaries.append(clean({
            "result_path": path,
            "mean_ap": summary["mean_ap"],
            "nd_score": summary["nd_score"],
            "tp_errors": summary["tp_errors"],
            "label_aps": summary["label_aps"],
            "label_tp_errors": summary["label_tp_errors"],
            "mean_dist_aps": summary["mean_dist_aps"],
        }))
    with open(args.out, "w") as f:
        json.dump(summaries, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
