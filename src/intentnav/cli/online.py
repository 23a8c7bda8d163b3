"""``replay`` and ``ros2``: the streaming estimator on a bag or as a ROS 2 node."""

from __future__ import annotations

import argparse
import functools
from pathlib import Path
from typing import Any

from intentnav.cli.common import force_output, online_options, online_stream, topic_flag, use_threads
from intentnav.cli.fields import add_fields, config_from, ranged


def cmd_replay(args: argparse.Namespace) -> int:
    from intentnav.data.rosmsgs import Topics
    from intentnav.io import write_json
    from intentnav.replay import replay

    use_threads(args)
    online_stream(args, False)  # refuse a bad checkpoint or option before the bag plays
    out = replay(
        args.bag,
        functools.partial(online_stream, args),
        args.video,
        args.rate,
        args.budget_ms,
        config_from(args, Topics),
    )
    print(
        f"{out['estimates']} estimates in {out['bag_seconds']:.0f} s of bag: latency median "
        f"{out['latency_median_ms']:.1f} ms, p99 {out['latency_p99_ms']:.1f} ms, {out['late_fraction']:.2%} "
        f"later than {args.budget_ms:g} ms; min_{args.k} ADE {out['min_ade_m']:.3f} m, random "
        f"{out['random_ade_m']:.3f} m over {out['scored']} scored"
    )
    if args.video is not None:
        print(f"wrote {args.video} ({out['video_frames']} frames)")
    if args.json is not None:
        write_json(out, args.json)
    return 0


def cmd_ros2(args: argparse.Namespace) -> int:
    from intentnav.online.ros2 import NodeConfig, require_rclpy, spin

    use_threads(args)
    require_rclpy()
    ros_args = [] if args.ros_args is None else ["--ros-args", *args.ros_args]
    spin(online_stream(args, True), config_from(args, NodeConfig), ros_args)
    return 0


def register(sub: Any) -> None:
    from intentnav.data.rosmsgs import Topics
    from intentnav.online.ros2 import NodeConfig

    p = sub.add_parser("replay", help="a bag through the streaming estimator at real time, optionally as a video")
    p.add_argument("bag", type=Path, help="a ROS 1 bag or ROS 2 bag folder")
    p.add_argument("--video", type=Path, default=None, help="also write the overlay video here (.mp4)")
    force_output(p)
    p.add_argument(
        "--rate",
        type=ranged(float, 0.0, 1000.0),
        default=1.0,
        help="times real time (default 1; 0: as fast as possible)",
    )
    p.add_argument(
        "--budget-ms", type=ranged(float, 1.0), default=60.0, help="an estimate later than this is late (default 60)"
    )
    p.add_argument("--json", type=Path, default=None, help="also write the summary here")
    online_options(p)
    add_fields(p.add_argument_group("topics"), Topics, rename=topic_flag)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("ros2", help="the streaming estimator as a ROS 2 node (extra [ros2])")
    online_options(p)
    add_fields(p.add_argument_group("node"), NodeConfig)
    p.add_argument(
        "--ros-args", nargs=argparse.REMAINDER, default=None, help="the rest goes to rclpy (e.g. --ros-args -p rate:=5)"
    )
    p.set_defaults(func=cmd_ros2)
