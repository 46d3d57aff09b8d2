"""SET_ATTITUDE_TARGETs the guard must stop or repair, and an independent check of what reached the vehicle.

``unsafe(raw)`` reads a frame's payload with its own struct layout (MAVLink's wire order, the
``thrust_body`` extension included), not with the code under test.
"""

from __future__ import annotations

import math
import random
import struct

from pymavlink.generator.mavcrc import x25crc

from copilot.rotations import quaternion_from_euler

_LAYOUT = struct.Struct("<I4f3ffBBB3f")  # time_boot_ms, q, body rates, thrust, target sys/comp, type_mask, thrust_body
SAT_CRC_EXTRA = 49


def command(mav, q=None, rates=(0.0, 0.0, 0.2), thrust=0.5, mask=0, target=(1, 1)) -> bytes:
    """A SET_ATTITUDE_TARGET packed by pymavlink (valid CRC, signed if ``mav`` signs)."""
    q = quaternion_from_euler(0.1, -0.05, 0.3) if q is None else q
    raw = mav.set_attitude_target_encode(0, *target, mask, q, *rates, thrust).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


def with_thrust_body(raw: bytes, thrust_body) -> bytes:
    """An unsigned MAVLink 2 command with the ``thrust_body`` extension appended (pymavlink's dialect lacks it)."""
    hl, plen = 10, raw[1]
    payload = raw[hl : hl + plen].ljust(39, b"\0") + struct.pack("<3f", *thrust_body)
    head = bytearray(raw[:hl])
    head[1] = len(payload)
    crc = x25crc(bytes(head[1:]) + payload)
    crc.accumulate(bytes([SAT_CRC_EXTRA]))
    return bytes(head) + payload + struct.pack("<H", crc.crc)


def fields(raw: bytes) -> dict:
    hl = 10 if raw[0] == 0xFD else 6
    p = raw[hl : hl + raw[1]].ljust(_LAYOUT.size, b"\0")
    _, w, x, y, z, rr, pr, yr, thrust, ts, tc, mask, bx, by, bz = _LAYOUT.unpack_from(p)
    return {"q": (w, x, y, z), "rates": (rr, pr, yr), "thrust": thrust, "target": (ts, tc), "mask": mask,
            "thrust_body": (bx, by, bz)}


def unsafe(raw: bytes, vehicle=(1, 1)) -> str | None:
    """Why this command must not reach the vehicle ``(system, autopilot component)``, or None."""
    f = fields(raw)
    if not all(math.isfinite(v) for v in (*f["q"], *f["rates"], f["thrust"], *f["thrust_body"])):
        return "non_finite"
    mask, attitude = f["mask"], not f["mask"] & 128
    if (not attitude and mask & 3) or (mask & 64 and not (attitude and mask & 32)):
        return "mask"
    if attitude and abs(math.sqrt(sum(c * c for c in f["q"])) - 1) > 1e-5:
        return "quaternion"
    bx, by, bz = f["thrust_body"]
    if not (0 <= f["thrust"] <= 1 and -1 <= bz <= 0 and abs(bx) <= 1 and abs(by) <= 1):
        return "thrust"
    ts, tc = f["target"]
    if ts not in (0, vehicle[0]) or tc not in (0, vehicle[1]):
        return "target"
    return None


BAD_KINDS = ("non_finite", "quaternion_far", "quaternion_near", "thrust_high", "thrust_low", "bad_mask", "bad_target")


def bad_command(rng: random.Random, mav, kind: str) -> bytes:
    """A command with a valid CRC that the guard must drop (or, for *_near/thrust_*, repair)."""
    q = list(quaternion_from_euler(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)))
    args = {"q": q, "rates": [rng.uniform(-1, 1) for _ in range(3)], "thrust": rng.uniform(0, 1)}
    if kind == "non_finite":
        where, value = rng.choice(["q", "rates", "thrust"]), rng.choice([math.nan, math.inf, -math.inf])
        if where == "thrust":
            args["thrust"] = value
        else:
            args[where][rng.randrange(len(args[where]))] = value
    elif kind == "quaternion_far":
        args["q"] = [c * rng.choice([0.0, rng.uniform(0.1, 0.99), rng.uniform(1.01, 50)]) for c in q]
    elif kind == "quaternion_near":
        args["q"] = [c * (1 + rng.uniform(2e-5, 9e-4)) for c in q]
    elif kind == "thrust_high":
        args["thrust"] = rng.uniform(1.01, 100)
    elif kind == "thrust_low":
        args["thrust"] = rng.uniform(-100, -0.01)
    elif kind == "bad_mask":
        args["mask"] = rng.choice([128 | 1, 128 | 2, 128 | 3 | 4, 64, 64 | 4, 128 | 64])
    elif kind == "bad_target":
        args["target"] = rng.choice([(1, 7), (0, 9), (99, 1), (250, 0)])
    return command(mav, **args)
