"""IPv4 UDP sockets of the drivers and the rig simulator (loopback in simulation)."""
import socket


def udp_socket(bind_address=None, bind_port=None, timeout=None):
    """An IPv4 UDP socket, bound if an address is given; ``timeout`` for blocking reads."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if bind_address is not None:
        sock.bind((bind_address, int(bind_port)))
    if timeout is not None:
        sock.settimeout(timeout)
    return sock


def peer_matches(addr, peer_address, peer_port):
    """The datagram's source is the configured peer (port 0 = any port of that address)."""
    return addr[0] == peer_address and (peer_port == 0 or addr[1] == peer_port)
