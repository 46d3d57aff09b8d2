"""`copilot sim`: the simulated quadrotor as a MAVLink vehicle, PX4 or ArduCopter."""

from __future__ import annotations

from copilot.links import PX4_SITL_PEERS
from copilot.cli.shared import lat_lon_alt, link, positive, system_id

AUTOPILOTS = ("px4", "ardupilot")


def register(sub) -> None:
    parser = sub.add_parser(
        "sim",
        help="run the simulated PX4 (or ArduCopter) quadrotor as a MAVLink vehicle",
        description="Run the built-in 6-DOF multirotor as a PX4-flavoured (or, with --autopilot ardupilot, an "
        "ArduCopter-flavoured) MAVLink vehicle (system 1, "
        "component 1 by default). Like PX4 SITL it sends to 127.0.0.1:14550 (QGroundControl) and "
        "127.0.0.1:14540 (MAVSDK) unless links are given. Stops cleanly on Ctrl-C or SIGTERM.",
    )
    parser.add_argument(
        "--link", action="append", metavar="URL", type=link,
        help="connection string, repeatable: udpin:HOST:PORT (listen; port 0 picks one), udpout:HOST:PORT "
        "(send to a listener), tcpin:HOST:PORT (TCP server) "
        f"(default: {' and '.join(PX4_SITL_PEERS)})",
    )
    parser.add_argument("--speed", type=positive, default=1.0,
                        help="simulated seconds per wall second (default: %(default)g, real time at 50 Hz)")
    parser.add_argument("--lockstep", action="store_true",
                        help="advance one 20 ms tick per SET_ATTITUDE_TARGET received, for fast deterministic "
                        "scripted flights; the clock runs free (times --speed) while no setpoints come")
    parser.add_argument("--system-id", type=system_id, default=1, help="MAVLink system id of the vehicle (default: %(default)s)")
    parser.add_argument("--home", type=lat_lon_alt, default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                        help="geodetic origin of the local frame, deg, deg, m AMSL (default: PX4 SITL's, Zurich)")
    autopilot_option(parser)
    parser.add_argument("--guid-options", type=int, default=0, metavar="BITS",
                        help="ArduPilot flavour: GUID_OPTIONS at boot; bit 3 (8) makes SET_ATTITUDE_TARGET's thrust "
                        "thrust instead of a climb rate (default: %(default)s)")
    parser.set_defaults(func=_sim)


def autopilot_option(parser) -> None:
    parser.add_argument("--autopilot", choices=AUTOPILOTS, default=AUTOPILOTS[0],
                        help="what the built-in vehicle speaks: PX4 or ArduCopter (its modes, parameters and "
                        "GUIDED attitude-target semantics; docs/autopilots.md) (default: %(default)s)")


def _sim(args) -> int:
    from sim.endpoint import DEFAULT_LINKS, serve
    from sim.vehicle import Home

    serve(args.link or list(DEFAULT_LINKS), speed=args.speed, lockstep=args.lockstep,
          system_id=args.system_id, home=Home(*args.home), autopilot=args.autopilot, guid_options=args.guid_options)
    return 0
