"""needle-actuator-sim: the simulated actuator as a process of its own, on any python-can
interface and channel, with the same fault injection as the driver's in-process simulator.

    needle-actuator-sim --interface remote --channel ws://127.0.0.1:54701/ \
        --bus-faults passive@0.01,bus_off@0.02 --restart-ms 500

It answers the driver's commands with status frames until SIGINT or SIGTERM (exit 0); a bus
that cannot be opened, a DBC that cannot be read or a bad option is a message and exit 2. It
prints one line once it is on the bus. (On this machine two processes share a bus through
python-can-remote's server, `python -m can_remote -i virtual -c NAME -H 127.0.0.1 -p PORT`:
always on 127.0.0.1.)
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from needle_driver.bus import BusError
from needle_driver.protocol import Protocol, ProtocolError
from needle_driver.simulator import ActuatorSimulator, FaultScheduleError, parse_bus_faults

MAX_RESTART_MS = 60_000


def _restart_ms(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_RESTART_MS:
        raise argparse.ArgumentTypeError(f"expected whole milliseconds in [0, {MAX_RESTART_MS}]"
                                         f", got {text!r}")
    return value


def _base_id(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer (0x020 or 32), got {text!r}") from None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="needle-actuator-sim", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--interface", default="virtual",
                        help="python-can interface (remote, socketcan, virtual...)")
    parser.add_argument("--channel", required=True,
                        help="its channel: ws://127.0.0.1:PORT/ for remote, vcan0, ...")
    parser.add_argument("--dbc", default="", help="CAN database (default: the bundled one)")
    parser.add_argument("--can-base-id", type=_base_id, default=0,
                        help="first ID of the device's block (as the driver's can_base_id)")
    parser.add_argument("--bus-faults", default="",
                        help="bus faults at needle depths (m), as the driver's "
                             "simulated_bus_faults: passive@0.01,bus_off@0.02")
    parser.add_argument("--restart-ms", type=_restart_ms, default=0,
                        help="after a bus-off the controller restarts by itself this much "
                             "later (SocketCAN's restart-ms); 0: never")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        protocol = Protocol(args.dbc or None, args.can_base_id or None)
        simulator = ActuatorSimulator(
            args.channel, protocol, bus_faults=parse_bus_faults(args.bus_faults),
            interface=args.interface,
            restart_after=args.restart_ms / 1000.0 if args.restart_ms else None)
    except (BusError, ProtocolError, FaultScheduleError) as error:
        print(f"needle-actuator-sim: {error}", file=sys.stderr)
        return 2
    stopping = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stopping.set())
    simulator.start()
    print(f"actuator simulator on {args.interface}:{args.channel}", flush=True)
    try:
        stopping.wait()
    finally:
        simulator.stop()
    print(f"actuator simulator stopped: {simulator.commands_received} commands received, "
          f"bus faults injected: {', '.join(f.value for f in simulator.injected) or 'none'}",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
