"""Weight average ("model soup") of segmentation checkpoints of one architecture (the soups of README.md).

    python docs/results/shifted_big_dev/soup.py --out runs/pointsafnet_soup3/best.pt \
        runs/pointsafnet_cam/best.pt runs/pointsafnet_cam3/best.pt runs/pointsafnet_cam3s7/best.pt
    python docs/results/shifted_big_dev/soup.py --out runs/pointsafnet_soup4/best.pt \
        assets/weights/pointsafnet.pt runs/pointsafnet_cam/best.pt runs/pointsafnet_cam3/best.pt \
        runs/pointsafnet_cam3s7/best.pt

Every floating-point parameter and BatchNorm buffer is the element-wise mean; integer buffers and the
metadata are the first checkpoint's, except `sample_spacing_m` (the members' mean; density matching) and
`soup` (the member paths). Read and written by `perception.models`' checkpoint functions.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
sys.path.insert(0, ROOT)  # run from a checkout

import torch  # noqa: E402

from perception.models import load_checkpoint, load_checkpoint_payload, save_checkpoint  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("members", nargs="+", help="checkpoints of one architecture")
    parser.add_argument("--out", required=True)
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    if os.path.exists(args.out) and not args.force:
        print(f"error: {args.out} exists (pass --force to replace it)", file=sys.stderr)
        return 2
    payloads = [load_checkpoint_payload(p) for p in args.members]
    if any(p["kwargs"] != payloads[0]["kwargs"] or p["name"] != payloads[0]["name"] for p in payloads):
        print("error: the members are not one architecture", file=sys.stderr)
        return 2
    model, _ = load_checkpoint(args.members[0])
    state = {
        k: torch.stack([p["state_dict"][k] for p in payloads]).mean(0) if v.is_floating_point() else v
        for k, v in payloads[0]["state_dict"].items()
    }
    model.load_state_dict(state)
    meta = dict(payloads[0]["meta"])
    meta["sample_spacing_m"] = sum(float(p["meta"]["sample_spacing_m"]) for p in payloads) / len(payloads)
    meta["soup"] = list(args.members)
    save_checkpoint(args.out, model, meta)
    spacing = meta["sample_spacing_m"]
    print(json.dumps({"out": args.out, "members": len(payloads), "sample_spacing_m": spacing}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
