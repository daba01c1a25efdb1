"""`safflower segment CLOUD --out DIR`: segment a user's cloud file and find its picking points.

The file is read by `perception.user_cloud.read_user_cloud` (any format of `perception.cloud_io`), perceived
by `perception.pipeline.perceive_oriented` and written by `perception.user_cloud.write_outputs` (labelled PLY
of every input row, picks.json, segmentation.png; every output in the file's units and frame). `--weights
auto` takes the shipped xyz model for a colourless cloud; `--up` names the file's up axis.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from perception.picking import VARIANTS, PickingConfig
from perception.pipeline import perceive_oriented
from perception.segment import auto_weights
from perception.user_cloud import OUTPUTS, file_frame_pick, pick_record, read_user_cloud, write_outputs
from perception.validate import check_out_dir
from safflower_cli.common import (
    accept_negative_camera,
    add_max_points_argument,
    add_pick_model_argument,
    add_segmenter_arguments,
    add_user_cloud_arguments,
    add_weights_argument,
    check_votes,
    pick_model_from_args,
    segmenter_from_args,
    user_preprocess_config,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower segment`."""
    parser.add_argument(
        "cloud",
        type=Path,
        help="point cloud file: .ply, .pcd, .xyz, .txt, .csv, .pts (x y z [r g b ...]), .npz",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    add_weights_argument(parser)
    parser.add_argument(
        "--camera",
        help="camera centre X,Y,Z in the cloud's frame and units (single-view clouds); default: the file's "
        "(PCD VIEWPOINT, dataset npz camera poses) or one estimated from a single depth view's pixel "
        "lattice; none: no camera",
    )
    accept_negative_camera(parser)
    parser.add_argument(
        "--units", choices=("auto", "m", "mm"), default="auto",
        help="units of the file (default auto: a cloud spanning more than 20 units is millimetres, with a "
        "warning); every output is in the file's units and frame",
    )  # fmt: skip
    add_user_cloud_arguments(parser)
    add_max_points_argument(parser)
    parser.add_argument(
        "--variant", choices=VARIANTS, default="corrected", help="picking rule (default corrected)"
    )
    add_pick_model_argument(parser)
    parser.add_argument(
        "--no-view-estimate",
        action="store_true",
        help="without a camera centre, do not estimate the view from the heads' fruit-ball caps (the "
        "corrected rule then makes no view correction; PickingConfig.view_free=False)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the network's point sampling")
    parser.add_argument("--force", action="store_true", help="replace the outputs of a non-empty --out")
    add_segmenter_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run `safflower segment`; prints one JSON object on stdout (the picks, in the file's units)."""
    out = check_out_dir(args.out, args.force, OUTPUTS, inputs=(args.cloud,))
    pre = user_preprocess_config(args)
    picking = PickingConfig(
        variant=args.variant, pick_model=pick_model_from_args(args), view_free=not args.no_view_estimate
    )
    check_votes(args)
    cloud = read_user_cloud(args.cloud, args.units, args.camera, "segment", not args.no_progress)
    weights = auto_weights(args.weights, cloud.colourless)
    if cloud.colourless:
        advice = (
            "" if weights == "pointsafnet_xyz" else "; --weights pointsafnet_xyz is the shipped xyz model"
        )
        print(
            f"safflower segment: {args.cloud} has no colours: segmenting with {weights}{advice}",
            file=sys.stderr,
        )
    if pre.max_points is not None and len(cloud.points) > pre.max_points:
        print(
            f"safflower segment: {len(cloud.points)} points, more than --max-points {pre.max_points}: "
            f"perceiving a random {pre.max_points}, every other point labelled from its nearest perceived "
            "point (--max-points 0: all)",
            file=sys.stderr,
        )
    if cloud.viewpoint is None and args.variant == "corrected" and args.no_view_estimate:
        print(
            "safflower segment: warning: no camera centre and --no-view-estimate: the corrected rule makes "
            "no view correction (each pick's 'view' is 'none')",
            file=sys.stderr,
        )
    elif cloud.viewpoint is None and args.variant == "corrected":
        print(
            "safflower segment: warning: no camera centre (--camera X,Y,Z, a PCD VIEWPOINT, or a single "
            "depth view to estimate it from): the corrected rule estimates the view from the heads' "
            "fruit-ball caps (each pick's 'view' says so; in-domain 93.5 % of heads within 5 mm against "
            "96.8 % with the camera)",
            file=sys.stderr,
        )
    segmenter = segmenter_from_args(args, cloud.colourless)
    result, up, scores = perceive_oriented(
        cloud.points, segmenter, args.up, view_points=cloud.viewpoint, picking_config=picking, seed=args.seed,
        preprocess_config=pre,
    )  # fmt: skip
    if result.failure:
        raise ValueError(f"{args.cloud}: {result.failure}")
    camera = None
    if cloud.viewpoint is not None:
        cams = cloud.to_file(cloud.viewpoint).tolist()
        camera = cams[0] if len(cams) == 1 else cams
    meta = {"cloud": str(args.cloud), "units": cloud.units, "up": up,
            "remove_ground": bool(args.remove_ground), "weights": str(weights), "variant": args.variant,
            "pick_model": picking.pick_model, "camera": camera, "max_points": pre.max_points}  # fmt: skip
    if np.any(cloud.origin):
        meta["perceived_relative_to"] = cloud.to_file(np.zeros(3)).tolist()
    if scores is not None:
        meta["up_confidence"] = {k: round(v, 4) for k, v in scores.items()}
    counts = write_outputs(out, result, meta, cloud)
    picks = [pick_record(file_frame_pick(p, cloud)) for p in result.picks if p.ok]
    print(json.dumps({"out": str(out), "units": cloud.units, **counts, "picks": picks}))
    return 0
