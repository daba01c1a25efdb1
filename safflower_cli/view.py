"""`safflower view CLOUD`: serve the interactive 3-D web view of a perceived cloud (`perception.viewer`), or
write `--screenshot PNG` of it and exit."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

import numpy as np

from perception.cli_common import note, print_report
from perception.frames import up_rotation
from perception.pipeline import choose_up, perceive
from perception.validate import check_output
from perception.viewer import build_scene, chromium_executable, load_view_input, screenshot, turned_view
from safflower_cli.common import (
    accept_negative_camera,
    add_segmenter_arguments,
    add_user_cloud_arguments,
    add_weights_argument,
    segmenter_from_args,
    user_preprocess_config,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower view`."""
    parser.add_argument(
        "cloud", type=Path, help="cloud file: .npz (safflower dataset), .ply, .pcd, .xyz, .txt"
    )
    add_weights_argument(parser)
    parser.add_argument(
        "--labels", choices=("predicted", "true"), default="predicted",
        help="organs from the network (default) or the file's true labels (labelled .npz / PLY)",
    )  # fmt: skip
    parser.add_argument(
        "--camera",
        help="camera centre X,Y,Z in the cloud's frame and units; default: the file's, or one estimated from "
        "a single depth view's pixel lattice; none: no camera",
    )
    accept_negative_camera(parser)
    parser.add_argument("--units", choices=("auto", "m", "mm"), default="auto", help="units of the file")
    add_user_cloud_arguments(parser)
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (0.0.0.0: every interface)")
    parser.add_argument(
        "--port",
        type=int,
        default=8080,
        help="port (default 8080; 0: any free one; a busy one: the next free one, said on stderr)",
    )
    parser.add_argument("--screenshot", type=Path, default=None, help="write a PNG of the page and exit")
    parser.add_argument("--force", action="store_true", help="replace an existing --screenshot file")
    parser.add_argument("--seed", type=int, default=0, help="seed of the network's point sampling")
    add_segmenter_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run `safflower view`: serve until Ctrl-C, or write `--screenshot` and exit."""
    import viser  # optional heavy: the web viewer, only when this command runs

    if args.screenshot is not None:
        check_output(args.screenshot, args.force, what="--screenshot", inputs=(args.cloud,))
        chromium_executable()  # fail before the work when there is no browser
    if not 0 <= args.port < 65536:
        raise ValueError(f"--port must be in 0..65535 (0: any free port), got {args.port}")
    view = load_view_input(args.cloud, args.units, args.camera)
    up = args.up
    if up == "auto":
        up, _ = choose_up(view.points, segmenter_from_args(args, view.colourless), args.seed)
    if up != "z":  # shown in the z-up frame the network works in
        view = turned_view(view, up_rotation(up))
    rng = np.random.default_rng(args.seed)
    pre = user_preprocess_config(args)
    if args.labels == "true":
        if view.labels is None:
            raise ValueError(f"{args.cloud} has no true labels; use --labels predicted")
        seen = perceive(
            view.points, labels=view.labels, view_points=view.view_points, rng=rng, preprocess_config=pre
        )
    else:
        segmenter = segmenter_from_args(args, view.colourless)
        seen = perceive(view.points, segmenter, view_points=view.view_points, rng=rng, preprocess_config=pre)
    if seen.failure:
        raise ValueError(f"{args.cloud}: {seen.failure}")
    stdout = sys.stdout  # the report's; viser's own messages (its banner, "Server stopped") go to stderr
    with contextlib.redirect_stdout(sys.stderr):
        server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
        try:
            server.gui.configure_theme(show_share_button=False)
            server.gui.main_panel.dock_right()
            build_scene(server, view, seen, show_truth=args.labels == "true")
            port = server.get_port()
            if args.port and port != args.port:
                note("view", f"port {args.port} is busy: serving on port {port} instead")
            url = f"http://{'127.0.0.1' if args.host in ('0.0.0.0', '') else args.host}:{port}/"
            picks = sum(p.ok for p in seen.picks)
            report = {"points": len(seen.points), "picks": picks}
            if args.screenshot is not None:
                screenshot(url, args.screenshot)
                print_report({"screenshot": str(args.screenshot), **report}, stdout)
                return 0
            print_report({"url": url, "port": port, **report}, stdout)
            note("view", f"{len(seen.points)} points, {picks} picks at {url} (Ctrl-C to stop)")
            while True:
                time.sleep(1.0)
        finally:
            server.stop()
