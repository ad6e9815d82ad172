"""Serving the simulated printer to other programs: a pseudo-terminal or a TCP port, and its `main`."""

from __future__ import annotations

import argparse
import os
import socket
import threading

from acetadesk.printing.simulator.config import SimulatorConfig
from acetadesk.printing.simulator.firmware import SimulatedUM2


def _pump(sim: SimulatedUM2, read_host, write_host, stop: threading.Event) -> None:
    def upstream() -> None:
        while not stop.is_set():
            data = read_host()
            if data is None:
                stop.set()
                return
            if data:
                sim.host_write(data)

    threading.Thread(target=upstream, daemon=True).start()
    while not stop.is_set():
        data = sim.host_read(4096, 0.05)
        if data:
            write_host(data)


def serve_pty(sim: SimulatedUM2) -> None:
    """Serve the printer on a pseudo-terminal (POSIX) and print its path; runs until interrupted."""
    import pty
    import tty

    master, slave = pty.openpty()
    tty.setraw(slave)
    print(os.ttyname(slave), flush=True)
    sim.attach()
    stop = threading.Event()

    def read_host() -> bytes:
        import select

        ready, _, _ = select.select([master], [], [], 0.05)
        return os.read(master, 4096) if ready else b""

    _pump(sim, read_host, lambda d: os.write(master, d), stop)


def serve_tcp(sim: SimulatedUM2, port: int, host: str = "127.0.0.1") -> None:
    """Serve the printer on TCP for ``socket://host:port``; each connection resets the board."""
    server = socket.create_server((host, port))
    print(f"socket://{host}:{server.getsockname()[1]}", flush=True)
    while True:
        conn, _ = server.accept()
        conn.settimeout(0.05)
        sim.attach()
        stop = threading.Event()

        def read_host(conn=conn) -> bytes | None:
            try:
                data = conn.recv(4096)
                return data or None
            except TimeoutError:
                return b""
            except OSError:
                return None

        try:
            _pump(sim, read_host, conn.sendall, stop)
        except OSError:
            pass
        finally:
            conn.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m acetadesk.printing.simulator --pty | --tcp PORT [--time-scale S]`` (`__main__`)."""
    parser = argparse.ArgumentParser(description="A simulated Ultimaker 2+ on a serial line")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal")
    group.add_argument("--tcp", type=int, metavar="PORT", help="serve on TCP (0: any free port)")
    parser.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="real seconds per simulated second (0.01 = 100 x faster)",
    )
    parser.add_argument("--latency-ms", type=float, default=0.0)
    args = parser.parse_args(argv)
    sim = SimulatedUM2(SimulatorConfig(time_scale=args.time_scale, reply_latency_s=args.latency_ms / 1000.0))
    try:
        if args.pty:
            serve_pty(sim)
        else:
            serve_tcp(sim, args.tcp)
    except KeyboardInterrupt:
        pass
    return 0
