"""`p2dx status` and `p2dx drive`: talk to a robot (real or emulated) through the driver."""

from __future__ import annotations

import argparse
import json
import math
import time

from p2dx_bridge.config_packet import ConfigPacket
from p2dx_bridge.driver import ConnectInfo, Driver, DriverSettings
from p2dx_bridge.robot_state import RobotState

__all__ = ["add_robot_parsers", "state_line", "state_dict"]


def state_dict(st: RobotState, t: float) -> dict[str, object]:
    """One SIP's decoded state as plain JSON-able values (mm, deg, mm/s, deg/s, V)."""
    return {
        "t": round(t, 3),
        "x_mm": round(st.x_mm, 1),
        "y_mm": round(st.y_mm, 1),
        "th_deg": round(math.degrees(st.heading_rad), 2),
        "v_mm_s": round(st.v_mm_s, 1),
        "w_deg_s": round(st.w_deg_s, 2),
        "left_mm_s": round(st.left_mm_s, 1),
        "right_mm_s": round(st.right_mm_s, 1),
        "battery_v": round(st.battery_v, 1),
        "stall": [bool(st.stall_left), bool(st.stall_right)],
        "motors": bool(st.motors_enabled),
        "sonar_mm": [None if not math.isfinite(r) else round(float(r)) for r in st.ranges_mm],
    }


def state_line(d: dict[str, object]) -> str:
    """A readable one-line view of :func:`state_dict`."""
    ranges = d["sonar_mm"]
    assert isinstance(ranges, list)
    sonar = " ".join("----" if r is None else f"{r:4d}" for r in ranges)
    stall = d["stall"]
    return (
        f"t={d['t']:7.2f}s x={d['x_mm']:8.1f} y={d['y_mm']:8.1f} th={d['th_deg']:7.2f}° "
        f"v={d['v_mm_s']:6.1f} ω={d['w_deg_s']:6.2f}°/s bat={d['battery_v']:.1f}V "
        f"motors={'on' if d['motors'] else 'off'}{' STALL' if any(stall) else ''} "  # type: ignore[arg-type]
        f"sonar[mm]: {sonar}"
    )


def _config_lines(cfg: ConfigPacket | None) -> list[str]:
    if cfg is None:
        return ["config: no CONFIG packet received within the window"]
    names = [f for f in cfg.__dataclass_fields__]
    return ["config: " + ", ".join(f"{n}={getattr(cfg, n)!r}" for n in names)]


def _driver_settings(args: argparse.Namespace, enable: bool) -> DriverSettings:
    return DriverSettings(baud=args.baud, enable_motors=enable, sonar=True)


def _print_info(info: ConnectInfo, as_json: bool) -> None:
    if as_json:
        cfg = info.config
        print(json.dumps({
            "name": info.name, "class": info.robot_class, "subclass": info.subclass,
            "config": None if cfg is None else {f: getattr(cfg, f) for f in cfg.__dataclass_fields__},
        }), flush=True)
        return
    print(f"connected: name={info.name!r} class={info.robot_class!r} subclass={info.subclass!r} "
          f"(params {info.params.subtype}, {info.attempts} sync attempts)", flush=True)
    for line in _config_lines(info.config):
        print(line, flush=True)


def cmd_status(args: argparse.Namespace) -> int:
    """Connect, print identity and CONFIG, then every SIP for N seconds and the SIP rate."""
    drv = Driver(args.port, _driver_settings(args, enable=False))
    try:
        info = drv.connect()
        _print_info(info, args.json)
        assert_state = drv.state
        t0 = time.monotonic()
        first = None
        n = 0
        while time.monotonic() - t0 < args.seconds:
            sip = drv.wait_sip()
            if sip is None or assert_state is None:
                continue
            now = time.monotonic()
            first = first if first is not None else now
            n += 1
            d = state_dict(assert_state, now - t0)
            print(json.dumps(d) if args.json else state_line(d), flush=True)
        span = (time.monotonic() - first) if first is not None else 0.0
        rate = (n - 1) / span if n > 1 and span > 0 else 0.0
        dec = drv.decoder
        summary = {"sips": n, "sip_rate_hz": round(rate, 2), "bad_checksum": dec.bad_checksum,
                   "bad_count": dec.bad_count, "resyncs": dec.resyncs}
        print(json.dumps({"summary": summary}) if args.json else
              f"{n} SIPs, {rate:.2f} SIPs/s, checksum errors {dec.bad_checksum}, resyncs {dec.resyncs}")
    finally:
        drv.close()
    return 0


def cmd_drive(args: argparse.Namespace) -> int:
    """Enable motors, drive VEL/RVEL for N seconds, stop, print the final odometry."""
    drv = Driver(args.port, _driver_settings(args, enable=True))
    try:
        info = drv.connect()
        if not args.json:
            print(f"connected to {info.name} ({info.subclass}); driving vel={args.vel} mm/s "
                  f"rvel={args.rvel} deg/s for {args.seconds} s", flush=True)
        st = drv.state
        t0 = time.monotonic()
        drv.drive(args.vel, args.rvel)
        while time.monotonic() - t0 < args.seconds:
            drv.wait_sip()
            drv.drive(args.vel, args.rvel)
        drv.drive(0, 0)
        settle = time.monotonic()
        while st is not None and time.monotonic() - settle < 3.0:
            drv.wait_sip()
            if abs(st.v_mm_s) < 1 and abs(st.w_deg_s) < 0.5:
                break
        if st is not None:
            d = state_dict(st, time.monotonic() - t0)
            print(json.dumps(d) if args.json else "final odometry: " + state_line(d), flush=True)
    finally:
        drv.close()
    return 0


def add_robot_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("status", help="connect and print robot status at each SIP")
    p.add_argument("--port", required=True, help="serial device, pty path or socket://HOST:PORT")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--baud", type=int, default=9600)
    p.add_argument("--json", action="store_true", help="JSON lines")
    p.set_defaults(func=cmd_status)
    d = sub.add_parser("drive", help="drive with fixed VEL/RVEL, then stop")
    d.add_argument("--port", required=True)
    d.add_argument("--vel", type=int, required=True, help="mm/s")
    d.add_argument("--rvel", type=int, default=0, help="deg/s")
    d.add_argument("--seconds", type=float, default=2.0)
    d.add_argument("--baud", type=int, default=9600)
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=cmd_drive)
