"""The app under test: a small pymavlink offboard script. Arm in OFFBOARD, climb, hold, report the height.

It paces itself on the vehicle's telemetry (one SET_ATTITUDE_TARGET per ATTITUDE), as an offboard
app on a companion computer does, so it flies the same against a vehicle sped up or not.
"""

from pymavlink import mavutil

VEHICLE = (1, 1)  # the autopilot's system and component
OFFBOARD = 6  # PX4's main mode
HOVER = 0.5  # normalised thrust that holds the simulated 2:1 quadrotor
CLIMB = 0.55
LEVEL = [1.0, 0.0, 0.0, 0.0]  # quaternion w, x, y, z
ATTITUDE_AND_THRUST = 0b00000111  # body rates ignored


def fly(url: str, climb_s: float = 2.0, hold_s: float = 3.0, timeout_s: float = 60.0) -> float:
    """Take off at ``url`` (a pymavlink connection string), climb ``climb_s``, hold ``hold_s`` (vehicle time); the height, m."""
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
    try:
        return _fly(conn, climb_s, hold_s, timeout_s)
    finally:
        conn.close()


def _fly(conn, climb_s, hold_s, timeout_s) -> float:
    mav, height, first_ms, ticks = conn.mav, 0.0, None, 0
    mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # say hello
    while True:
        msg = conn.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "COMMAND_ACK"], blocking=True, timeout=timeout_s)
        if msg is None:
            raise TimeoutError("no telemetry")
        if (msg.get_srcSystem(), msg.get_srcComponent()) != VEHICLE:
            continue  # the co-pilot speaks as a component of its own
        if msg.get_type() == "LOCAL_POSITION_NED":
            height = -msg.z
        elif msg.get_type() == "COMMAND_ACK" and msg.result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"command {msg.command} refused: {msg.result}")
        elif msg.get_type() == "ATTITUDE":
            ticks += 1
            if ticks % 50 == 0:
                mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if ticks == 10:  # a stream of setpoints first: PX4 wants one before OFFBOARD
                mav.command_long_send(*VEHICLE, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                      mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, 0, 0, 0, 0, 0)
            elif ticks == 20:
                mav.command_long_send(*VEHICLE, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                first_ms = msg.time_boot_ms
            flown = 0.0 if first_ms is None else (msg.time_boot_ms - first_ms) / 1000
            if flown > climb_s + hold_s:
                return height
            thrust = 0.0 if first_ms is None else CLIMB if flown < climb_s else HOVER
            mav.set_attitude_target_send(msg.time_boot_ms, *VEHICLE, ATTITUDE_AND_THRUST, LEVEL, 0, 0, 0, thrust)
