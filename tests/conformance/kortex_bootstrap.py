"""Run one official Kortex example unchanged against an emulator on other ports.

    OFFICIAL_PYTHON kortex_bootstrap.py TCP_PORT[,UDP_PORT] EXAMPLE.py [example args...]

Runs under the official client's Python (protobuf 3.x), so it imports nothing from this repo.
The examples hard-code TCP port 10000 and UDP port 10001; ``TCPTransport.connect`` and
``UDPTransport.connect`` are wrapped so that these become the emulator's ports (the transport
keeps the address the example asked for, so the client's own UDP-port check sees 10001). The
exit code is the example's own (``exit(main())`` or 0 when it falls through). As with
``python EXAMPLE.py``, the example's folder comes first on sys.path (107 imports its ``kbhit``).
"""
import os
import runpy
import sys

from kortex_api.TCPTransport import TCPTransport
from kortex_api.UDPTransport import UDPTransport

KORTEX_TCP_PORT = 10000
KORTEX_UDP_PORT = 10001


def _redirect(transport_cls, kortex_port: int, target: int) -> None:
    connect = transport_cls.connect

    def redirected(self, ip, port):
        asked = int(port)
        connect(self, ip, target if asked == kortex_port else asked)
        self.address = (ip, asked)

    transport_cls.connect = redirected


def main() -> None:
    ports, example, *rest = sys.argv[1:]
    tcp, _, udp = ports.partition(",")
    _redirect(TCPTransport, KORTEX_TCP_PORT, int(tcp))
    if udp:
        _redirect(UDPTransport, KORTEX_UDP_PORT, int(udp))
    sys.argv = [example] + rest
    sys.path[0] = os.path.dirname(os.path.abspath(example))  # as `python EXAMPLE.py` would have it
    runpy.run_path(example, run_name="__main__")


if __name__ == "__main__":
    main()
