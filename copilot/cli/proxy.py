"""`copilot proxy` and `copilot demo`: the co-pilot between pilots and a vehicle (the simulator's, for demo)."""

from __future__ import annotations

import argparse
import os

from copilot import vehicle_defaults
from copilot.cli.progress import DB_EXAMPLE, DEFAULT_DB
from copilot.cli.shared import TASKS, fail, link, positive
from copilot.cli.sim import autopilot_option
from copilot.conventions import CONFIDENCE_RULES
from copilot.links import PX4_SITL_PEERS
from copilot.options import DEFAULT_API, DEFAULT_VEHICLE, CopilotOptions
from copilot.skills.authority import AUTHORITIES

DEMO_TASK = "C"
"""The task `copilot demo` arms a session on."""
SIM_LINK = DEFAULT_VEHICLE.replace("udpin:", "udpout:", 1)
"""What `copilot sim --link` takes to send where the proxy's default vehicle link listens."""
_OPTIONS = CopilotOptions()


def register(sub) -> None:
    _proxy_parser(sub)
    _demo_parser(sub)


def _proxy_parser(sub) -> None:
    parser = sub.add_parser(
        "proxy",
        help="run the MAVLink proxy between pilots (GCS, MAVSDK, scripts) and a vehicle",
        description="Forward MAVLink between pilot-side links and one vehicle link, unchanged except "
        "the pilot's commands (SET_ATTITUDE_TARGET, MANUAL_CONTROL sticks), which the co-pilot blends with its MPC assist at the authority the skill "
        "scores give (--mode). Serves the REST API (--api). Defaults follow PX4 "
        "SITL: QGroundControl (UDP 14550) and MAVSDK apps (UDP 14540) need no configuration, and the "
        f"vehicle is the built-in simulator started with `copilot sim --link {SIM_LINK}`.",
    )
    parser.add_argument("--vehicle", default=DEFAULT_VEHICLE, type=link, metavar="URL",
                        help=f"the vehicle's connection string (default: %(default)s, where "
                        f"`copilot sim --link {SIM_LINK}` sends)")
    _proxy_options(parser)
    parser.set_defaults(func=_proxy)


def _demo_parser(sub) -> None:
    parser = sub.add_parser(
        "demo",
        help="start the simulator, the proxy, the co-pilot and its API together and print how to connect",
        description=f"Run the built-in simulated PX4 quadrotor behind the MAVLink co-pilot ({_OPTIONS.mode}, the "
        f"shipped bundle, a session armed on task {DEMO_TASK}) and its REST API in one process. Fly it with "
        "`copilot pilot`, QGroundControl, MAVProxy or a MAVSDK app as printed; Ctrl-C stops.",
    )
    _proxy_options(parser, default_task=DEMO_TASK)
    parser.add_argument("--speed", type=positive, default=1.0,
                        help="simulated seconds per wall second (default: %(default)g, real time)")
    autopilot_option(parser)
    parser.set_defaults(func=_demo)


def _proxy_options(parser, default_task: str | None = None) -> None:
    parser.add_argument("--pilot", action="append", type=link, metavar="URL",
                        help="a pilot-side connection string (udpin:, udpout:, tcpin:, tcp:HOST:PORT), repeatable "
                        f"(default: {' and '.join(PX4_SITL_PEERS)}, where QGroundControl and MAVSDK apps listen)")
    parser.add_argument("--tlog", metavar="PATH", help="record every frame, both directions, to this .tlog")
    parser.add_argument("--max-thrust", type=positive, default=None, metavar="N",
                        help="vehicle thrust at normalised thrust 1.0, newtons "
                        f"(default: the simulator's, {vehicle_defaults.MAX_THRUST:.2f})")
    parser.add_argument("--assume-vehicle-defaults", action="store_true",
                        help="use the documented defaults for what the vehicle does not publish (hover thrust, tilt "
                        "and yaw-rate limits, ArduCopter's GUID_OPTIONS; a vehicle that sends no heartbeat is taken "
                        "for PX4); without, the co-pilot passes the commands through and /health lists what it lacks "
                        "(docs/autopilots.md)")
    parser.add_argument("--stats-every", type=float, default=10.0, metavar="S",
                        help="log the per-endpoint frame counters every S seconds, 0 never (default: %(default)g)")
    signing = parser.add_argument_group(
        "MAVLink 2 signing", "A key file holds the 32-byte secret as 64 hex digits (`openssl rand -hex 32`; from a "
        "MAVProxy passphrase: `printf %s PASSPHRASE | sha256sum | cut -c1-64`) or as 32 raw bytes, and must be "
        "readable by its owner only (chmod 600).")
    signing.add_argument("--pilot-key", metavar="FILE", default=None,
                         help="check the pilots' signed frames with this key: badly signed or replayed ones are "
                         "dropped and counted (/health, /metrics)")
    signing.add_argument("--require-signing", action="store_true",
                         help="drop unsigned pilot frames too (needs --pilot-key)")
    signing.add_argument("--vehicle-key", metavar="FILE", default=None,
                         help="sign what the co-pilot changes or adds for the vehicle with this key (default: "
                         "--pilot-key; with neither, signed frames it would change go out unchanged); a key "
                         "other than --pilot-key re-signs every signed pilot frame for the vehicle")
    signing.add_argument("--signing-state", metavar="FILE", default=None,
                         help="keep the pilot streams' last signing timestamps in this file, so a restart does not "
                         "accept a replayed frame (default: beside --pilot-key, as KEY.streams)")
    copilot = parser.add_argument_group("co-pilot")
    copilot.add_argument("--mode", type=_mode, default=_OPTIONS.mode,
                         help="nsc (no shared control), sd-sc, md-sc, md-sc-ref (reference-aware D), "
                         "md-sc-plan (z from the session's task plan) or fixed:ALPHA (default: %(default)s)")
    copilot.add_argument("--bundle", metavar="PATH", default=None,
                         help="model bundle folder (default: the one shipped in the package)")
    copilot.add_argument("--authority", choices=tuple(AUTHORITIES), default=_OPTIONS.authority,
                         help="score -> alpha: the paper's step map, or with hysteresis, dwell and slew "
                         "(default: %(default)s)")
    copilot.add_argument("--confidence", choices=CONFIDENCE_RULES, default=_OPTIONS.confidence,
                         help="how classifier uncertainty enters the scores (default: %(default)s)")
    copilot.add_argument("--task", choices=(*TASKS, "none") if default_task else TASKS, default=default_task,
                         help="arm a session on this task at start-up (default: "
                         + (f"{default_task}; none: no session, POST /session arms one)" if default_task
                            else "none; POST /session arms one)"))
    copilot.add_argument("--trainee", default=_OPTIONS.trainee, help="the trainee's name for that session")
    copilot.add_argument("--api", default=DEFAULT_API, metavar="HOST:PORT",
                         help="REST API listener (default: %(default)s; port 0 picks one)")
    copilot.add_argument("--api-token", default=os.environ.get("COPILOT_API_TOKEN") or None, metavar="TOKEN",
                         help="Bearer token the API requires, >= 16 characters; needed for a non-loopback --api "
                         "(default: $COPILOT_API_TOKEN, which, unlike an argument, other users cannot read in ps)")
    copilot.add_argument("--record", metavar="DIR", default=None,
                         help="write one row per decision to DIR/decisions-<time>.parquet")
    copilot.add_argument("--progress-db", metavar="URL", default=None,
                         help=f"store each finished session's summary here: a SQLAlchemy URL ({DB_EXAMPLE}) or "
                         f"a SQLite file path, 'off' not at all (default: {DEFAULT_DB})")


def _mode(text: str) -> str:
    from copilot.skills.decision import parse_mode

    try:
        return parse_mode(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _proxy_config(args):
    from pathlib import Path

    from copilot.mavlink.signing import load_key
    from copilot.proxy import DEFAULT_PILOTS, ProxyConfig
    from copilot.signing_state import default_path

    if args.require_signing and not args.pilot_key:
        raise ValueError("--require-signing needs --pilot-key FILE")
    if args.signing_state and not args.pilot_key:
        raise ValueError("--signing-state keeps what --pilot-key checks: it needs --pilot-key FILE")
    config = ProxyConfig(pilots=args.pilot or list(DEFAULT_PILOTS), tlog=args.tlog,
                         stats_every_s=args.stats_every, require_signing=args.require_signing,
                         assume_defaults=args.assume_vehicle_defaults,
                         pilot_key=load_key(args.pilot_key) if args.pilot_key else None,
                         vehicle_key=load_key(args.vehicle_key) if args.vehicle_key else None,
                         signing_state=Path(args.signing_state or default_path(args.pilot_key)) if args.pilot_key else None)
    if getattr(args, "vehicle", None):
        config.vehicle = args.vehicle
    if args.max_thrust:
        config.max_thrust = args.max_thrust
    return config


def _copilot_options(args):
    from pathlib import Path

    return CopilotOptions(
        mode=args.mode, bundle=Path(args.bundle) if args.bundle else None, authority=args.authority,
        confidence=args.confidence, task=None if args.task == "none" else args.task, trainee=args.trainee,
        api=args.api, api_token=args.api_token,
        record=Path(args.record) if args.record else None, progress_db=_progress_db(args.progress_db))


def _progress_db(text: str | None) -> str | None:
    """The progress store's URL: ``text``, the default file where None, nothing where 'off'."""
    if text == "off":
        return None
    from copilot.progress.store import default_url

    return text or default_url()


def _proxy(args, builtin_vehicle: bool = False) -> int:
    import asyncio

    from copilot.links import until_signalled
    from copilot.service import serve

    try:
        asyncio.run(until_signalled(serve(_proxy_config(args), _copilot_options(args), builtin_vehicle,
                                          speed=getattr(args, "speed", 1.0),
                                          autopilot=getattr(args, "autopilot", "px4"))))
    except (ValueError, OSError) as error:  # a bad bundle, API address or busy port: say so, no traceback
        return fail(f"copilot {args.command}", error)
    return 0


def _demo(args) -> int:
    return _proxy(args, builtin_vehicle=True)
