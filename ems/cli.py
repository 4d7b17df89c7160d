"""The ``ems`` command line: ``ems cycles``, ``ems vehicles``, ``ems strategies`` (``ems --help``).

Exit codes: 0 success, 2 bad input (the message says what to fix).
"""
from __future__ import annotations

import argparse
import sys


def _cycles(args) -> int:
    import cycles

    rows = []
    for n in cycles.names():
        c = cycles.load(n)
        s = c.stats()
        rows.append((n, s["duration [s]"], s["distance [km]"], s["max speed [km/h]"], s["mean speed [km/h]"],
                     "yes" if c.gear is not None else ""))
    print(f"{'cycle':8s} {'duration [s]':>12s} {'distance [km]':>13s} {'max [km/h]':>10s} {'mean [km/h]':>11s}  gear schedule")
    for r in rows:
        print(f"{r[0]:8s} {r[1]:12.0f} {r[2]:13.3f} {r[3]:10.1f} {r[4]:11.1f}  {r[5]}")
    return 0


def _vehicles(args) -> int:
    import models

    print(f"{'vehicle':14s} {'topology':12s} {'mass [kg]':>9s} {'engine [kW]':>11s} {'motor [kW]':>10s} {'battery':>22s}  description")
    for n in models.vehicle_names():
        v = models.load_vehicle(n)
        motor = f"{v.motor.max_power_W / 1e3:.1f}" if v.motor is not None and hasattr(v.motor, "max_power_W") else "-"
        batt = f"{v.battery.nominal_voltage_V:.0f} V {v.battery.capacity_Ah:.1f} Ah" if v.battery is not None else "-"
        print(f"{n:14s} {v.topology:12s} {v.chassis.mass_kg:9.0f} {v.engine.max_power_W / 1e3:11.1f} {motor:>10s} {batt:>22s}  {v.description[:60]}")
    return 0


def _strategies(args) -> int:
    import ems

    for name in ems.strategy_names():
        cls = ems.strategy_class(name)
        doc = (cls.__doc__ or "").strip().splitlines()[0]
        print(f"{name:11s} {cls.__name__:19s} {doc}")
        if args.settings:
            for k, v in cls.defaults.items():
                print(f"{'':11s}   {k} = {v!r}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ems", description="HEV energy management toolbox: drive cycles, vehicles, backward model.")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("cycles", help="list the shipped drive cycles with their statistics").set_defaults(func=_cycles)
    sub.add_parser("vehicles", help="list the shipped vehicles").set_defaults(func=_vehicles)
    st = sub.add_parser("strategies", help="list the energy-management strategies (ems.strategy names)")
    st.add_argument("--settings", action="store_true", help="also list each strategy's settings and defaults")
    st.set_defaults(func=_strategies)
    return p


def main(argv=None) -> int:
    """Entry point of the ``ems`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:  # CycleError, VehicleDataError, ...: one line that says what to fix
        print(f"ems: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
