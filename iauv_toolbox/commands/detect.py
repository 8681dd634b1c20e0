"""``iauv detect``: find the panel's target in an image and print its pose in the camera frame.

Exit status: 0 the panel was found, 1 no panel in the image, 2 an error (unreadable, empty,
corrupt or huge image, featureless or missing template, invalid configuration or option).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

EXIT_FOUND, EXIT_NOT_FOUND, EXIT_ERROR = 0, 1, 2


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "detect",
        help="find the panel target in an image and print its pose (camera frame)",
        description=(
            "Detect the panel's target (ORB + homography + planar PnP, paper §4.1) in IMAGE and "
            "print the pose of the target centre in the camera frame, OpenCV axes (x right, "
            "y down, z forward; metres) with the target's roll, pitch, yaw in degrees (0, 0, 0 "
            "when it faces the camera squarely and upright; ZYX about the camera axes: yaw "
            "about the optical axis, pitch about the image vertical, roll about the image "
            "horizontal). Defaults come from the configuration (panel.target, "
            "vehicle.camera, perception). Exit status 0 found, 1 not found, 2 error."
        ),
    )
    p.add_argument("image", metavar="IMAGE", help="image file (PNG, JPEG, ...), undistorted")
    p.add_argument("--config", metavar="FILE", help="configuration YAML (default: built-in)")
    p.add_argument(
        "--template",
        metavar="PNG",
        help="template image of the target, upright (default: panel.target.template_file)",
    )
    p.add_argument(
        "--template-width-m",
        type=float,
        metavar="W",
        help="printed width of the target [m]; its height follows from the image's aspect "
        "ratio (required with --template; default: panel.target.width_m)",
    )
    p.add_argument(
        "--hfov-deg",
        type=float,
        metavar="F",
        help="horizontal field of view of the camera [deg] (default: vehicle.camera.hfov_deg)",
    )
    p.add_argument(
        "--intrinsics",
        type=float,
        nargs=4,
        metavar=("FX", "FY", "CX", "CY"),
        help="calibrated intrinsics [px] instead of --hfov-deg",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--debug-image",
        metavar="PNG",
        help="write the image with keypoints, inliers and the target outline drawn on it "
        f"(extension one of {', '.join(DEBUG_IMAGE_EXTENSIONS)}; an existing file is kept "
        "unless --force)",
    )
    p.add_argument("--force", action="store_true", help="replace an existing --debug-image file")
    p.set_defaults(func=run)


#: File types ``--debug-image`` can be written as (OpenCV picks the encoder by extension).
DEBUG_IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _check_debug_image(args: argparse.Namespace) -> str | None:
    """Why ``--debug-image`` cannot be written, or None (checked before any work)."""
    from pathlib import Path

    out = Path(args.debug_image)
    if out.suffix.lower() not in DEBUG_IMAGE_EXTENSIONS:
        return (
            f"--debug-image {args.debug_image!r}: needs an image extension "
            f"({', '.join(DEBUG_IMAGE_EXTENSIONS)})"
        )
    inputs = [Path(x) for x in (args.image, args.template) if x is not None]
    if any(out.exists() and i.exists() and out.resolve() == i.resolve() for i in inputs):
        return f"--debug-image {args.debug_image!r}: is an input image; it would be overwritten"
    if out.is_dir():
        return f"--debug-image {args.debug_image!r}: is a folder"
    if out.exists() and not args.force:
        return f"--debug-image {args.debug_image!r}: exists; pass --force to replace it"
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        return f"--debug-image {args.debug_image!r}: folder {str(parent)!r} does not exist"
    import os

    if not os.access(parent, os.W_OK):
        return f"--debug-image {args.debug_image!r}: folder {str(parent)!r} is not writable"
    return None


def _error(msg: str, as_json: bool) -> int:
    if as_json:
        print(json.dumps({"detected": False, "error": msg}))
    print(f"iauv detect: error: {msg}", file=sys.stderr)
    return EXIT_ERROR


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from ..config import ConfigError, load_config
    from ..geometry.camera import camera_matrix
    from ..perception import PanelDetector, TemplateError, draw_debug, read_image
    from ..perception.pose import target_rpy_in_camera
    from ..perception.template import build_template, resolve_template_path

    if args.template_width_m is not None and not (
        math.isfinite(args.template_width_m) and args.template_width_m > 0
    ):
        return _error(f"--template-width-m must be > 0 [m], is {args.template_width_m}", args.json)
    if args.hfov_deg is not None and not math.isfinite(args.hfov_deg):
        return _error(f"--hfov-deg must be finite, is {args.hfov_deg}", args.json)
    if args.debug_image is not None:
        problem = _check_debug_image(args)
        if problem is not None:
            return _error(problem, args.json)
    try:
        cfg = load_config(args.config)
    except ConfigError as err:
        return _error(str(err), args.json)
    pc = cfg.perception
    try:
        if args.template is not None:
            if args.template_width_m is None:
                return _error("--template needs --template-width-m (the printed width)", args.json)
            tpl_img = read_image(args.template, pc.max_image_pixels)
            width_m = float(args.template_width_m)
            height_m = width_m * tpl_img.shape[0] / tpl_img.shape[1]
        else:
            t = cfg.panel.target
            tpl_img = read_image(resolve_template_path(t.template_file), pc.max_image_pixels)
            width_m = (
                float(args.template_width_m) if args.template_width_m is not None else t.width_m
            )
            height_m = width_m * t.height_m / t.width_m
        template = build_template(tpl_img, width_m, height_m, pc)
        image = read_image(args.image, pc.max_image_pixels)
    except TemplateError as err:
        return _error(str(err), args.json)

    h, w = image.shape[:2]
    if args.intrinsics is not None:
        fx, fy, cx, cy = args.intrinsics
        if not all(math.isfinite(v) for v in args.intrinsics) or fx <= 0 or fy <= 0:
            return _error(
                f"--intrinsics must be finite with FX, FY > 0, are {args.intrinsics}", args.json
            )
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    else:
        hfov = args.hfov_deg if args.hfov_deg is not None else cfg.vehicle.camera.hfov_deg
        try:
            K = camera_matrix(hfov, w, h)
        except ValueError as err:
            return _error(f"--hfov-deg: {err}", args.json)

    detector = PanelDetector(pc, template)
    try:
        res = detector.detect_in_camera(image, K)
    except ValueError as err:
        return _error(str(err), args.json)

    if args.debug_image:
        drawn = draw_debug(image, detector.last_debug)
        try:
            written = cv2.imwrite(args.debug_image, cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR))
        except cv2.error as err:
            written = False
            log_msg = " ".join(err.msg.split())
        else:
            log_msg = "the encoder refused it"
        if not written:
            return _error(f"--debug-image: cannot write {args.debug_image} ({log_msg})", args.json)

    if res is None:
        reason = detector.last_debug.reason or "no panel"
        if args.json:
            print(json.dumps({"detected": False, "reason": reason}))
        else:
            print(f"no panel found in {args.image} ({reason})")
        return EXIT_NOT_FOUND

    rpy = np.degrees(target_rpy_in_camera(res.rvec))
    x, y, z = (float(v) for v in res.tvec)
    out: dict[str, Any] = {
        "detected": True,
        "frame": "camera (OpenCV: x right, y down, z forward)",
        "pose": {
            "x_m": x,
            "y_m": y,
            "z_m": z,
            "roll_deg": float(rpy[0]),
            "pitch_deg": float(rpy[1]),
            "yaw_deg": float(rpy[2]),
        },
        "range_m": res.range_m,
        "inliers": res.inliers,
        "matches": res.matches,
        "reprojection_rms_px": res.reprojection_rms_px,
        "correlation": None if not math.isfinite(res.correlation) else res.correlation,
        "visible_fraction": res.visible_fraction,
        "std_position_m": [float(v) for v in np.sqrt(np.diag(res.covariance_camera)[3:])],
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"panel found: x {x:+.3f} m  y {y:+.3f} m  z {z:+.3f} m   "
            f"roll {rpy[0]:+.1f}  pitch {rpy[1]:+.1f}  yaw {rpy[2]:+.1f} deg   "
            f"({res.inliers} inliers of {res.matches} matches, "
            f"reprojection {res.reprojection_rms_px:.2f} px)"
        )
    return EXIT_FOUND
