"""`statrack fly`: a follow-target mission, in the embedded simulator (`--sim`) or against
PX4/ArduPilot SITL or a vehicle (`--connect`). Every run writes a JSON report."""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import time
from dataclasses import asdict, is_dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from tracker.paths import DEFAULT_PATH, DEFAULT_POSTPROCESS, PATHS, POSTPROCESS

from .common import CommandError, parse_box
from .preflight import (SIM_SOURCE, check_box, check_source_spec, check_tracker, check_writable, is_sim_source,
                        probe_frame)
from .signing import OPTION as SIGNING_OPTION, add_signing_argument, signing_from_args
from .threads import add_threads_argument, apply_threads

if TYPE_CHECKING:
    from tracker.runtime import RuntimeConfig

log = logging.getLogger(__name__)

# The tracking latency charged per frame in lockstep: about what each costs in the companion on a
# 2-core CPU (the spiking model: the int8 path's frame time, crops and map-back included).
LOCKSTEP_LATENCY_MS = {"truth": 5.0, "opencv-mil": 30.0, "spiking": 40.0}
LOCKSTEP_STEP_MS = 10  # the simulator's physics step: one lockstep step each


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a follow-target mission (embedded simulator or a real autopilot)",
                       description="Connect, wait until ready, take off to the follow height, acquire the target, "
                                   "follow it, and end by hold, return or land. --sim starts the embedded simulator "
                                   "and its rendered camera; --connect flies SITL or a vehicle.")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--sim", action="store_true", help="start the embedded simulator and camera")
    where.add_argument("--connect", metavar="URL",
                       help="MAVLink URL of the autopilot, in MAVSDK's or pymavlink's spelling for either link: "
                            "udpin://0.0.0.0:14540 (PX4 SITL), tcpout://127.0.0.1:5760 (ArduPilot SITL), "
                            "serial:///dev/ttyACM0:57600")
    p.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4")
    p.add_argument("--link", choices=["pymavlink", "mavsdk"], default="pymavlink",
                   help="client library for the autopilot link")
    p.add_argument("--source", help="with --connect: camera index, video file, RTSP/HTTP URL, image folder, or "
                                    "sim:URL (the rendered world, seen from the autopilot's pose read on its "
                                    "second MAVLink port URL; its target is announced, so no --box)")
    p.add_argument("--source-fps", type=float,
                   help="frame rate to play a video file or image folder at (default: the file's own, else 30)")
    p.add_argument("--box", help="initial target box x,y,w,h in the first frame (default in --sim and with "
                   "--source sim:URL: the simulator's announced target)")
    cam = p.add_argument_group("camera geometry (--connect with a real camera; --sim renders its own)")
    cam.add_argument("--camera", metavar="FILE",
                     help="the camera's intrinsics, distortion and image size: an OpenCV calibration file (the YAML "
                          "cv2.FileStorage writes after cv2.calibrateCamera) or a ROS camera_info YAML")
    cam.add_argument("--hfov", type=float, metavar="DEG",
                     help="instead of --camera: the horizontal field of view of an ideal camera (default 80)")
    cam.add_argument("--mount-pitch", type=float, metavar="DEG", default=-45.0,
                     help="the camera's pitch below the horizon, negative down (default -45)")
    p.add_argument("--gcs", metavar="URL",
                   help="with --connect --link mavsdk: a second MAVLink connection to the autopilot for the ground "
                        "station's camera-tracking protocol (MAVSDK keeps its own connection to itself; the pymavlink "
                        "link carries the protocol)")
    add_signing_argument(p, "the autopilot link (--link pymavlink; MAVSDK cannot sign), the ground station's "
                            "commands that reach the companion on it, and with --sim the simulator's links")
    p.add_argument("--allow-untrained", action="store_true",
                   help="with --connect: fly a spiking tracker with fresh (untrained) weights anyway")
    p.add_argument("--tracker", default="demo",
                   help="demo (the shipped trained model, default), a checkpoint or .onnx file, statrack / statrack_s "
                        "/ statrack_demo (fresh weights), opencv-mil, or truth (--sim or --source sim:URL)")
    p.add_argument("--checkpoint", help="weights for the spiking tracker")
    p.add_argument("--path", choices=["auto", *PATHS], default=DEFAULT_PATH,
                   help="spiking tracker compute path; auto = the fastest one that stays exact to the fp32 "
                        "reference: int8 for a checkpoint on the int8 weight grid (the shipped demo model), "
                        "the reference itself for float weights")
    p.add_argument("--postprocess", choices=list(POSTPROCESS), default=DEFAULT_POSTPROCESS,
                   help=f"spiking tracker box post-processing (default {DEFAULT_POSTPROCESS}, as statrack eval "
                        "and RuntimeConfig()): damped (size damped by score, box held when the score is low, one "
                        "network pass a frame), damped-flip (damped, with the network's maps averaged with the "
                        "mirrored crops', twice the network time) or ostrack (the network's box as is)")
    add_threads_argument(p, why="the camera, the link, the recorder and, with --sim, the simulator need a core "
                            "of their own")
    p.add_argument("--unguided", action="store_true",
                   help="the tracker searches around its own last box instead of the box filter's prediction")
    p.add_argument("--filter", action="append", default=[], metavar="KEY=VALUE",
                   help="change one box/ground filter setting (companion.filter.FilterConfig, e.g. "
                        "box_gate_mahalanobis=5); repeatable; the run's settings are recorded")
    p.add_argument("--safety", action="append", default=[], metavar="KEY=VALUE",
                   help="change one safety governor setting (companion.safety.SafetyConfig: max_speed, "
                        "geofence_radius_m, setpoint_ttl_s, lost_action, low_battery_pct, low_battery_action, "
                        "...); repeatable; the run's settings are recorded")
    p.add_argument("--seconds", type=float, default=60.0, help="how long to follow")
    p.add_argument("--seed", type=int, default=0, help="simulated world and vehicle seed")
    p.add_argument("--scenario", choices=["random", "demo", "endurance"], default="random",
                   help="--sim world: random (seeded drive), demo (scripted turns, stop-and-go, a crossing "
                        "look-alike at 40 s, a bridge over the road at 75 s) or endurance (one steady circle with "
                        "nothing in the way, followable for hours: soak tests)")
    p.add_argument("--end", choices=["hold", "return", "land"], default="hold", help="how the mission ends")
    p.add_argument("--no-takeoff", action="store_true", help="the vehicle is already flying")
    p.add_argument("--height", type=float, default=15.0, help="follow height above home (m)")
    p.add_argument("--distance", type=float, default=15.0, help="stand-off distance (m)")
    p.add_argument("--sim-boot-time", type=float, help="simulated seconds until armable (default: the autopilot's)")
    p.add_argument("--gimbal", action="store_true",
                   help="with --sim: the simulated vehicle carries a stabilised gimbal that reports its attitude "
                        "(statrack sim --gimbal); the camera renders from it and the geometry uses it")
    p.add_argument("--lockstep", action="store_true",
                   help="with --sim: simulated time in lockstep with the simulator, advanced in 10 ms steps "
                        "only when the companion has finished with each one; the same seed gives the same "
                        "flight on any machine, as fast as the tracker allows (default: real time)")
    p.add_argument("--sim-latency-ms", type=float,
                   help="with --lockstep: the simulated time each frame's tracking costs, so the closed loop "
                        "still sees a delay (default: " + ", ".join(f"{k} {v:g}" for k, v in
                                                                     LOCKSTEP_LATENCY_MS.items()) + " ms)")
    p.add_argument("--report", default="runs/fly/report.json", help="JSON report path")
    p.add_argument("--dry-run", action="store_true",
                   help="connect and run camera, tracker, filters, controller and safety governor, record and report "
                        "as a flight does, but send no arm, mode change or setpoint: to check a camera and a target "
                        "on the ground (the report and plot show the setpoints that would have been sent)")
    p.add_argument("--quiet", action="store_true",
                   help="no live status (a line kept up to date in a terminal, else a log line every 5 s)")
    p.add_argument("--sample-resources", type=float, metavar="SECONDS",
                   help="every SECONDS of mission time during the follow, sample this process's memory (RSS), "
                        "threads and open descriptors, the recording's size and the simulator's memory into the "
                        "report's `resources` (a soak test: benchmarks/bench_soak.py)")
    rec = p.add_argument_group("recording (every run records one MCAP file; see README: Recorded flights)")
    rec.add_argument("--record", help="MCAP recording path (default: runs/fly/<UTC time>.mcap)")
    rec.add_argument("--no-record", action="store_true", help="do not record this run")
    rec.add_argument("--record-format", choices=["jpeg", "png", "none"], default="jpeg",
                     help="camera frames in the recording: jpeg (small), png (lossless: exact tracker reruns), none")
    rec.add_argument("--record-quality", type=int, default=90, help="JPEG quality of recorded frames (1-100)")
    rec.add_argument("--record-fps", type=float, help="store at most this many frames per second (default: all)")
    rec.add_argument("--tlog", help="also write the MAVLink traffic of the link as a .tlog (pymavlink link)")
    rec.add_argument("--video", help="after the run: the overlay video (.mp4), from the recording")
    rec.add_argument("--plot", help="after the run: the flight plot (.png), from the recording")
    p.set_defaults(run=run)


def _start_simulator(args: argparse.Namespace) -> tuple[subprocess.Popen, str, str, str | None]:
    """The simulator process with two links: one for the autopilot client, one for the camera bridge."""
    from .sim import loopback_links, start_simulator

    # the API link, the camera's, and with MAVSDK the ground-station protocol's own
    sim_urls, client_urls = loopback_links(args.autopilot, 3 if args.link == "mavsdk" else 2)
    extra = ["--seed", str(args.seed)]
    if args.lockstep:  # time starts when both lockstep links (the vehicle's, the camera's) have joined
        extra += ["--lockstep", "--lockstep-clients", "2"]
    if args.signing_key is not None:  # the file, not the key: a command line is visible to every user
        extra += [SIGNING_OPTION, str(Path(args.signing_key).resolve())]
    if args.sim_boot_time is not None:
        extra += ["--boot-time", str(args.sim_boot_time)]
    if args.gimbal:
        extra += ["--gimbal"]
    proc = start_simulator(args.autopilot, sim_urls, extra, log_level="WARNING")  # returns once it listens
    return proc, client_urls[0], client_urls[1], (client_urls[2] if len(client_urls) > 2 else None)


def lockstep_latency_ms(args: argparse.Namespace) -> float:
    """--sim-latency-ms, or the default for the tracker in use."""
    if args.sim_latency_ms is not None:
        if not (args.sim_latency_ms >= 0 and args.sim_latency_ms < 10_000):
            raise CommandError(f"--sim-latency-ms must be between 0 and 10000, got {args.sim_latency_ms:g}")
        return float(args.sim_latency_ms)
    return LOCKSTEP_LATENCY_MS.get(args.tracker, LOCKSTEP_LATENCY_MS["spiking"])


def make_clock(args: argparse.Namespace):
    """The mission's one clock: the wall clock, or simulated time with --lockstep."""
    from companion.clock import LockstepClock, MonotonicClock

    if not args.lockstep:
        if args.sim_latency_ms is not None:
            raise CommandError("--sim-latency-ms needs --lockstep")
        return MonotonicClock()
    if not (args.sim or is_sim_source(args.source)):
        raise CommandError("--lockstep needs the embedded simulator: --sim, or --connect to `statrack sim --lockstep` "
                           "with --source sim:URL")
    return LockstepClock(step_ms=LOCKSTEP_STEP_MS, latency_s=lockstep_latency_ms(args) / 1000.0)


def runtime_config(args: argparse.Namespace) -> "RuntimeConfig":
    """The spiking tracker's settings from fly's --path and --postprocess (with their defaults:
    `RuntimeConfig()`)."""
    from tracker.runtime import runtime_from_options

    return runtime_from_options(args.path, args.postprocess)


def _tracker(args: argparse.Namespace):
    from companion.truth_tracker import TruthTracker
    from tracker.factory import create_tracker, is_untrained
    from tracker.runtime import SpikingTracker, describe_runtime

    if args.tracker == "truth":
        if not (args.sim or is_sim_source(args.source)):
            raise CommandError("--tracker truth needs a simulated world: --sim or --source sim:URL")
        return TruthTracker()
    if args.connect and is_untrained(args.tracker, args.checkpoint):
        if not args.allow_untrained:
            raise CommandError(f"--tracker {args.tracker} has no trained weights (give --checkpoint, or use the shipped "
                               "model: --tracker demo); --allow-untrained flies it anyway")
        log.warning("flying %s with fresh, untrained weights (--allow-untrained)", args.tracker)
    tracker = create_tracker(args.tracker, args.checkpoint, runtime_config(args))
    if isinstance(tracker, SpikingTracker):
        log.info("spiking tracker %s: %s", tracker.name, describe_runtime(tracker.config))
    return tracker


def _recording_path(args: argparse.Namespace) -> Path | None:
    if args.no_record:
        if args.video or args.plot:
            raise CommandError("--video and --plot are made from the recording: drop --no-record")
        return None
    if args.record:
        return Path(args.record)
    return Path("runs/fly") / (datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ") + ".mcap")


def _checkpoint_used(args: argparse.Namespace) -> str | None:
    from tracker.factory import DEMO, default_checkpoint

    if args.checkpoint:
        return str(Path(args.checkpoint).resolve())
    if args.tracker == DEMO and default_checkpoint() is not None:
        return str(default_checkpoint())
    return None


def _run_config(args: argparse.Namespace, cfg, camera, tracker, world_cfg, threads: int) -> dict:
    runtime = getattr(tracker, "config", None)
    return {
        "argv": sys.argv[1:],
        "mission": {"follow": asdict(cfg.follow), "safety": asdict(cfg.safety), "filter": asdict(cfg.filter),
                    "setpoint_hz": cfg.setpoint_hz, "seconds": cfg.seconds, "end_action": cfg.end_action},
        "camera": asdict(camera),
        "tracker": {"name": getattr(tracker, "name", args.tracker), "spec": args.tracker,
                    "checkpoint": _checkpoint_used(args),
                    "runtime": asdict(runtime) if is_dataclass(runtime) else None,
                    "torch_threads": threads},
        "autopilot": args.autopilot, "link": args.link, "simulated": bool(args.sim or is_sim_source(args.source)), "seed": args.seed,
        "lockstep": bool(args.lockstep), "dry_run": bool(args.dry_run),
        "sim_latency_ms": lockstep_latency_ms(args) if args.lockstep else None,
        "world": asdict(world_cfg) if world_cfg is not None else None,
    }


def check_arguments(args: argparse.Namespace) -> None:
    """What the command line alone can tell, checked before anything loads or opens."""
    from companion.vehicle.base import LinkError
    from companion.vehicle.urls import parse_mavlink_url

    if args.source_fps is not None and not (args.source_fps > 0 and args.source_fps <= 1000):
        raise CommandError(f"--source-fps must be a positive frame rate, got {args.source_fps:g}")
    if args.signing_key is not None and args.link == "mavsdk":
        raise CommandError(f"{SIGNING_OPTION} needs --link pymavlink: MAVSDK cannot sign MAVLink (the mavsdk package "
                           "has no signing setting), so its link would be refused by a signing autopilot")
    if args.gimbal and not args.sim:
        raise CommandError("--gimbal is the simulator's (--sim); a real vehicle's gimbal is read whenever it reports")
    if args.sim or is_sim_source(args.source):
        if args.camera or args.hfov is not None:
            raise CommandError("--camera and --hfov describe a real camera: the simulated one has its own")
    if args.sim:
        if args.source or args.gcs:
            raise CommandError("--source and --gcs are for --connect: --sim makes its own camera and links")
        return
    if args.gcs and args.link != "mavsdk":
        raise CommandError("--gcs is for --link mavsdk: the pymavlink link carries the ground station's protocol")
    try:
        if args.gcs:
            parse_mavlink_url(args.gcs)
        parse_mavlink_url(args.connect)
        if is_sim_source(args.source):
            parse_mavlink_url(args.source[len(SIM_SOURCE):])
    except LinkError as exc:
        raise CommandError(str(exc)) from None
    if not args.source:
        raise CommandError("--connect needs --source: a camera index, video file, stream URL, image folder, "
                           "or sim:URL for the rendered world")
    if is_sim_source(args.source):
        if args.box:
            raise CommandError("--box is not needed with --source sim:URL: the world announces its target")
        return
    if args.camera and args.hfov is not None:
        raise CommandError("--camera gives the lens: drop --hfov")
    if args.camera and not Path(args.camera).is_file():
        raise CommandError(f"--camera {args.camera}: no such calibration file")
    check_source_spec(args.source)
    if not args.box:
        raise CommandError("--connect needs --box x,y,w,h: the target in the camera's first frame")
    parse_box(args.box)


def _real_camera(args: argparse.Namespace, frame_shape: tuple[int, ...]):
    """The camera model of --camera FILE or --hfov/--mount-pitch, checked against the first frame."""
    from companion.camera_calibration import camera_from_options, load_camera
    from companion.geometry import CameraError

    height, width = int(frame_shape[0]), int(frame_shape[1])
    try:
        if args.camera:
            camera = load_camera(args.camera, mount_pitch_deg=args.mount_pitch)
            camera.check_frame(frame_shape)
        else:
            if args.hfov is None:
                log.warning("no --camera calibration: assuming an ideal %dx%d camera with an 80 degree field of view "
                            "(ground positions are only as right as that guess)", width, height)
            camera = camera_from_options(80.0 if args.hfov is None else args.hfov, args.mount_pitch, width, height)
    except CameraError as exc:
        raise CommandError(str(exc)) from None
    log.info("camera %dx%d, focal %.1f px, mount pitch %.0f deg", camera.width, camera.height, camera.focal_x,
             camera.mount_pitch_deg)
    return camera


def _with_resource_sampler(interval_s: float, observer, record_path: Path | None, sim_proc):
    """The flight's observer with a resource sampler beside it (`--sample-resources`)."""
    from companion.observers import ObserverGroup
    from companion.resource_sampler import ResourceSampler

    if not (interval_s > 0):
        raise CommandError(f"--sample-resources must be a positive number of seconds, got {interval_s:g}")
    others = {"simulator": sim_proc.pid} if sim_proc is not None else {}
    return ObserverGroup(observer, ResourceSampler(interval_s, record_path, others))


def _sim_world(args: argparse.Namespace, boot_s: float, start_when_up: bool):
    """The simulated world of --sim or --source sim:URL, from --scenario and --seed."""
    from sim_bridge.world import WorldConfig, demo_world, endurance_world

    if start_when_up:  # another process's autopilot: world time starts once the vehicle is up
        world_kw = dict(seed=args.seed, start_ne=(args.distance, 0.0), start_delay_s=8.0,
                        duration_s=args.seconds + 120.0)
    else:  # the target waits where the camera will look after takeoff, until the vehicle is up
        world_kw = dict(seed=args.seed, start_ne=(args.distance, 0.0),
                        start_delay_s=boot_s + args.height / 1.5 + 8.0, duration_s=args.seconds + 120.0)
    worlds = {"demo": demo_world, "endurance": endurance_world}
    return worlds[args.scenario](**world_kw) if args.scenario in worlds else WorldConfig(**world_kw)


def run(args: argparse.Namespace) -> int:
    from companion.config_overrides import with_overrides
    from companion.control import FollowConfig
    from companion.filter import FilterConfig
    from companion.geometry import CameraModel
    from companion.mission import Mission, MissionConfig
    from companion.sources import FolderSource, SimulatedCamera, VideoSource
    from companion.status_line import StatusLine
    from companion.truth_score import TruthScore
    from companion.vehicle.base import LinkError
    from companion.vehicle.mavsdk_link import MavsdkLink
    from companion.vehicle.pymavlink_link import PymavlinkLink

    from companion.recording import Recorder, RecordingConfig
    from companion.safety import SafetyConfig
    from companion.tlog import MavlinkTap

    check_arguments(args)
    signing = signing_from_args(args)  # pre-flight: a bad key file is refused before anything loads or connects
    record_path = _recording_path(args)
    check_writable(Path(args.report), "report")  # pre-flight: before anything loads or connects
    if record_path is not None:
        check_writable(record_path, "recording")
    if args.tlog and args.link != "pymavlink":
        raise CommandError("--tlog needs --link pymavlink (MAVSDK keeps its MAVLink traffic to itself)")
    record_cfg = RecordingConfig(image_format=args.record_format, jpeg_quality=args.record_quality,
                                 image_fps=args.record_fps)
    try:
        filter_cfg = FilterConfig(guide_tracker=not args.unguided).with_overrides(args.filter)
        safety_cfg = with_overrides(SafetyConfig(), args.safety, "safety")
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    clock = make_clock(args)
    threads = apply_threads(args)
    simulated = bool(args.sim or is_sim_source(args.source))
    first_image = box = None
    if not simulated:  # pre-flight: the camera delivers a frame and the box lies inside it
        first_image = probe_frame(args.source)
        box = parse_box(args.box)
        check_box(box, first_image.shape)
        camera = _real_camera(args, first_image.shape)
    tracker = _tracker(args)
    log.info("tracker: %s (%d torch thread%s)", getattr(tracker, "name", args.tracker), threads,
             "" if threads == 1 else "s")
    if first_image is not None:  # pre-flight: the tracker loads and runs on that frame
        check_tracker(tracker, first_image, box)
    cfg = MissionConfig(seconds=args.seconds, takeoff=not args.no_takeoff, end_action=args.end,
                        initial_box=box,
                        follow=FollowConfig(standoff_m=args.distance, height_m=args.height),
                        filter=filter_cfg, safety=safety_cfg,
                        ready_timeout_s=180.0)
    sim_proc = None
    source = link = recorder = tap = mission = observer = gcs_link = None
    interrupted: KeyboardInterrupt | None = None
    gcs_url = args.gcs
    world_cfg = None
    recording_stats = None
    try:
        if simulated:
            from sim_bridge.boot_times import BOOT_TIME_S
            from sim_bridge.bridge import SimCameraBridge, StartWhenUp
            from sim_bridge.camera import CameraConfig
            from sim_bridge.world import World

            if args.sim:
                sim_proc, api_url, cam_url, gcs_url = _start_simulator(args)
            else:
                api_url, cam_url = args.connect, args.source[len(SIM_SOURCE):]
            cam_cfg = CameraConfig()
            boot = args.sim_boot_time if args.sim_boot_time is not None else BOOT_TIME_S[args.autopilot]
            world_cfg = _sim_world(args, boot, start_when_up=not args.sim)
            world = World.build(world_cfg)
            # the simulator's true box needs no image unless the run records one
            images = not (args.tracker == "truth" and record_path is None)
            world_time = None if args.sim else StartWhenUp(height_m=0.8 * args.height)
            try:
                bridge = SimCameraBridge(cam_url, world, cam_cfg, seed=args.seed, clock=clock, images=images,
                                         world_time=world_time, signing=signing)
            except Exception as exc:  # pymavlink raises many types for refused sockets
                raise CommandError(f"--source {args.source or cam_url}: cannot open the simulator's camera link: "
                                   f"{exc}") from None
            source = SimulatedCamera(bridge, clock=clock)
            camera = CameraModel(cam_cfg.width, cam_cfg.height, cam_cfg.hfov_deg, cam_cfg.mount_pitch_deg, cam_cfg.gimbal)
        else:
            api_url = args.connect
            source = (FolderSource(args.source, fps=args.source_fps, clock=clock) if Path(args.source).is_dir()
                      else VideoSource(args.source, fps=args.source_fps))
        try:
            link = (MavsdkLink(api_url, args.autopilot, clock=clock) if args.link == "mavsdk"
                    else PymavlinkLink(api_url, args.autopilot, clock=clock, signing=signing))
            if not args.sim:  # pre-flight: the autopilot answers before anything is asked of it
                with clock.participant():  # in lockstep, the simulator's time moves while we wait
                    link.connect(timeout=30.0)
        except LinkError as exc:
            raise CommandError(f"--connect {args.connect}: {exc}") from None
        if record_path is not None:
            recorder = Recorder(record_path, _run_config(args, cfg, camera, tracker, world_cfg, threads), record_cfg,
                                clock=clock)
            log.info("recording to %s", record_path)
        if isinstance(link, PymavlinkLink) and (recorder is not None or args.tlog):
            tap = MavlinkTap(args.tlog, recorder)
            link.attach_tap(tap)
        gcs = None
        from companion.gcs import GroundStationInterface

        if isinstance(link, PymavlinkLink):  # the camera-tracking protocol rides on the pymavlink link
            gcs = GroundStationInterface(link, camera.width, camera.height)
        elif gcs_url is not None:  # MAVSDK keeps its MAVLink to itself: a connection of our own
            from companion.gcs_link import GroundStationLink

            try:
                gcs_link = GroundStationLink(gcs_url, clock)
            except LinkError as exc:
                raise CommandError(f"--gcs {gcs_url}: {exc}") from None
            gcs = GroundStationInterface(gcs_link, camera.width, camera.height)
        if args.dry_run:
            from companion.dry_run import DryRunLink

            link = DryRunLink(link)
            log.warning("dry run: nothing that could move the vehicle will be sent")
        # scored against the simulator's truth where there is one; a real camera has none
        observer = TruthScore(cfg.follow.standoff_m, cfg.follow.height_m) if simulated else None
        if args.sample_resources is not None:
            observer = _with_resource_sampler(args.sample_resources, observer, record_path, sim_proc)
        mission = Mission(link, source, tracker, camera, cfg, gcs=gcs, recorder=recorder, clock=clock,
                          observer=observer)
        status = None if args.quiet else StatusLine(mission.status).start()
        wall_start = time.monotonic()
        try:
            report = mission.run()
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: the mission has held; its report is still
            interrupted = exc             # written below, then the program ends as interrupted (130 / 143)
            report = mission.report()
        finally:
            if status is not None:
                status.stop()
        wall_s = time.monotonic() - wall_start
    finally:
        if link is not None:
            link.close()
        if gcs_link is not None:
            gcs_link.close()
        if tap is not None:
            tap.close()
        if recorder is not None:
            recording_stats = recorder.close(summary=mission.report() if mission is not None else None)
        if source is not None:
            source.close()
        if sim_proc is not None:
            from .sim import stop_simulator

            stop_simulator(sim_proc)
    for key, value in TruthScore.empty_report().items():  # the same keys without truth, nothing measured
        report.setdefault(key, value)
    report.update(tracker=getattr(tracker, "name", args.tracker), autopilot=args.autopilot, link=args.link,
                  simulated=simulated, seed=args.seed, torch_threads=threads, lockstep=bool(args.lockstep),
                  sim_latency_ms=lockstep_latency_ms(args) if args.lockstep else None,
                  wall_time_s=round(wall_s, 3), mission_time_s=round(mission.t(), 3), dry_run=bool(args.dry_run))
    guard = getattr(link, "signing", None)  # the pymavlink link's signature guard (--signing-key)
    report["signing"] = guard.counts() if guard is not None else None
    if args.dry_run:  # what the counts mean here: computed, kept back
        report["setpoints_on_the_wire"] = 0
    outputs = {}
    if recording_stats is not None:
        report["recording"] = recording_stats
        outputs["recording"] = recording_stats["path"]
    if args.tlog:
        outputs["tlog"] = args.tlog
    out = Path(args.report)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")  # first: a failed video or plot must not lose it
    if recording_stats is not None and (args.video or args.plot):
        from companion.commands.replay import write_outputs
        from companion.recording_stream import open_recording
        from companion.replay import replay
        from tracker.errors import StatrackError

        try:
            recording = open_recording(record_path)  # lazily: a long flight's frames do not fit in memory
            outputs.update(write_outputs(recording, replay(recording, "recorded", progress=False), args.video,
                                         args.plot, args.tlog, progress=False))
        except StatrackError as exc:
            log.warning("no video/plot for this run: %s", exc)
    d, h = report["distance_error_m"], report["height_error_m"]
    print(f"end state: {report['end_state']}; frames {report['frames']} ({report['frames_not_found']} without "
          f"the target found), target in view "
          f"{_pct(report['in_view_fraction'])}, tracker IoU {_num(report['tracker_iou_mean'])}")
    print(f"distance error mean {_num(d['mean'])} m, RMS {_num(d['rms'])} m; height error RMS {_num(h['rms'])} m; "
          f"setpoints {report['setpoint_rate_hz']:.1f} Hz; latency p50 {_num(report['latency_ms']['p50'])} ms")
    print(f"{len(report['safety_events'])} safety events; report: {out}")
    for name, path in outputs.items():
        print(f"{name}: {path}")
    if interrupted is not None:
        raise interrupted
    return 0 if not report["end_state"].startswith("failed") else 1


def _num(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"
