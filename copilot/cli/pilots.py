"""`copilot pilot` flies a synthetic pilot over MAVLink; `copilot pilots` lists and shows the profiles."""

from __future__ import annotations

from copilot.cli.shared import TASKS, fail, link, positive, profiles_option, system_id


def register(sub) -> None:
    _pilot_parser(sub)
    _pilots_parser(sub)


def _pilot_parser(sub) -> None:
    parser = sub.add_parser(
        "pilot",
        help="fly a task as a synthetic pilot over MAVLink (through the proxy or straight at the sim)",
        description="Fly task A, B or C as one of the synthetic pilot profiles over MAVLink: arm, switch "
        "to OFFBOARD, take off to the task's start, stream SET_ATTITUDE_TARGET at the vehicle's "
        "telemetry rate (50 Hz), then land and disarm; with --input manual, the same pilot on a "
        "gamepad as QGroundControl sends it: MANUAL_CONTROL at 25 Hz in STABILIZED. Prints the "
        "tracking error; exits 1 if the flight failed.",
    )
    parser.add_argument("--profile", default="novice-2",
                        help="pilot profile: expert-1..6, novice-1..6, progressive-1..10, uneven-1..3, or one of "
                        "--profiles (default: %(default)s; `copilot pilots list` shows them)")
    profiles_option(parser)
    parser.add_argument("--task", choices=TASKS, default="C", help="task to fly (default: %(default)s)")
    parser.add_argument("--connect", type=link, default="udpin:0.0.0.0:14540",
                        help="udpin:HOST:PORT (listen for a vehicle that sends to us, as a MAVSDK app does; "
                        "`copilot demo` and `copilot sim` send to 14540), udpout:HOST:PORT (send to a listening "
                        "proxy or sim), tcp:/tcpin: likewise (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pilot's noise (default: %(default)s)")
    parser.add_argument("--system-id", type=system_id, default=255,
                        help="our MAVLink system id (default: %(default)s, like a ground station)")
    parser.add_argument("--target-system", type=system_id, default=None,
                        help="fly only the vehicle with this system id (default: the first that beats)")
    parser.add_argument("--timeout", type=positive, default=None,
                        help="give the flight up after this many wall seconds (default: never)")
    parser.add_argument("--copilot-api", default=None, metavar="URL",
                        help="the co-pilot's REST API (e.g. http://127.0.0.1:8000): start its session clock when "
                        "the task begins, so it assists a trainee who never holds still at the start")
    parser.add_argument("--trainee", default=None, metavar="NAME",
                        help="the trainee's name for that session, as `copilot progress` lists it "
                        "(default: the profile's name)")
    parser.add_argument("--input", choices=("attitude", "manual"), default="attitude",
                        help="attitude: SET_ATTITUDE_TARGET in OFFBOARD at 50 Hz; manual: MANUAL_CONTROL sticks in "
                        "STABILIZED as QGroundControl's joystick sends them (25 Hz, 1/1000 steps) (default: %(default)s)")
    parser.add_argument("--key", metavar="FILE", default=None,
                        help="sign every frame with this MAVLink 2 signing key file (64 hex digits or 32 raw bytes, "
                        "owner-only), for a co-pilot started with --pilot-key (and --require-signing)")
    parser.set_defaults(func=_pilot)


def _pilot(args) -> int:
    import asyncio

    from copilot.mavlink.signing import load_key
    from sim.pilot_endpoint import fly_session
    from sim.pilot_session import PilotSession
    from sim.profile_files import get_profile
    from sim.tasks import get_task

    try:
        profile = get_profile(args.profile, args.profiles or ())
        key = load_key(args.key) if args.key else None
    except ValueError as error:  # an unknown profile, a key file not to use
        return fail("copilot pilot", error)
    session = PilotSession(profile, get_task(args.task), seed=args.seed, target_system=args.target_system,
                           input=args.input)
    report = asyncio.run(fly_session(session, args.connect, system_id=args.system_id, timeout=args.timeout,
                                     copilot_api=args.copilot_api, trainee=args.trainee, key=key))
    print(report.summary())
    return 1 if report.error else 0


def _pilots_parser(sub) -> None:
    parser = sub.add_parser("pilots", help="list the synthetic pilot profiles, or show one as TOML")
    actions = parser.add_subparsers(dest="pilots_command", required=True, metavar="ACTION")
    listing = actions.add_parser("list", help="every profile by group, with its weak sub-skills")
    profiles_option(listing)
    listing.set_defaults(func=_pilots_list)
    show = actions.add_parser("show", help="one profile in the TOML format of --profiles files")
    show.add_argument("name", help="profile name, e.g. novice-2")
    profiles_option(show)
    show.set_defaults(func=_pilots_show)


def _pilots_list(args) -> int:
    from sim.profile_files import profile_sets

    sets = profile_sets(args.profiles or ())
    width = max([16] + [len(p.name) + 2 for profiles in sets.values() for p in profiles])  # one column for all
    for group, profiles in sets.items():
        print(f"{group}:")
        for p in profiles:
            level = f"level {p.level:2d}  " if p.level else ""
            print(f"  {p.name:<{width}}{level}weak: {', '.join(p.weak_subskills) or '-'}")
    return 0


def _pilots_show(args) -> int:
    from sim.profile_files import dump_profiles, get_profile

    try:
        print(dump_profiles([get_profile(args.name, args.profiles or ())]), end="")
    except ValueError as error:
        return fail("copilot pilots show", error)
    return 0
