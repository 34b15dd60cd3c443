"""What tests that start processes share: a free loopback UDP port, and ending the processes they started."""
import socket
import subprocess

__all__ = ["free_udp_port", "end_processes"]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (the OS's choice)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def end_processes(*procs) -> None:
    """Terminate every process still running, then wait for each (kill after 5 s)."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
