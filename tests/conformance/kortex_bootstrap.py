"""Run one official Kortex example unchanged against an emulator on another port.

    OFFICIAL_PYTHON kortex_bootstrap.py PORT EXAMPLE.py [example args...]

Runs under the official client's Python (protobuf 3.x), so it imports nothing from this repo.
The examples hard-code TCP port 10000; ``TCPTransport.connect`` is wrapped so that 10000 becomes
PORT. The exit code is the example's own (``exit(main())`` or 0 when it falls through).
"""
import runpy
import sys

from kortex_api.TCPTransport import TCPTransport

KORTEX_TCP_PORT = 10000


def main() -> None:
    port, example, *rest = sys.argv[1:]
    target = int(port)
    connect = TCPTransport.connect

    def redirected(self, ip, tcp_port):
        return connect(self, ip, target if int(tcp_port) == KORTEX_TCP_PORT else tcp_port)

    TCPTransport.connect = redirected
    sys.argv = [example] + rest
    runpy.run_path(example, run_name="__main__")


if __name__ == "__main__":
    main()
