"""
A network link between two network namespaces that loses and delays packets, in user space.

Where ``tc netem`` is missing (no ``sch_netem`` in the kernel, no packet filter), the two
namespaces can still be joined through a link whose faults the test controls: one TAP device in
each namespace, and a forwarder here that copies every Ethernet frame from one device to the
other, dropping each with probability ``loss`` (a seeded generator) and handing on the others
``delay`` seconds after they came (their order kept).  ARP, IP multicast (DDS discovery) and
UDP unicast all cross it as they would cross a wire.

The devices are created in this process's namespace, attached to their file descriptors there,
and then moved (``ip link set DEV netns NS``): a TAP device keeps its descriptor across the move,
so one process holds both ends.
"""

import errno
import fcntl
import heapq
import os
import random
import select
import struct
import subprocess
import threading
import time

__all__ = ['LinkRefused', 'UserspaceLink']

_TUNSETIFF = 0x400454ca
_IFF_TAP = 0x0002
_IFF_NO_PI = 0x1000
_FRAME = 65536


class LinkRefused(OSError):
    """The kernel or the sandbox does not let the link be made (the reason is the message)."""


def _ip(*args):
    done = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30)
    if done.returncode:
        raise LinkRefused(f'ip {" ".join(args)}: {done.stderr.strip()}')


def _attach(name):
    try:
        fd = os.open('/dev/net/tun', os.O_RDWR | os.O_NONBLOCK)
    except OSError as exc:
        raise LinkRefused(f'cannot open /dev/net/tun: {exc}') from exc
    try:
        fcntl.ioctl(fd, _TUNSETIFF, struct.pack('16sH', name.encode(), _IFF_TAP | _IFF_NO_PI))
    except OSError as exc:
        os.close(fd)
        raise LinkRefused(f'cannot create the TAP device {name}: {exc}') from exc
    return fd


class UserspaceLink:
    """
    ``with UserspaceLink({'ns_a': ('tapA', '10.0.0.1/24'), 'ns_b': (...)}, loss=0.02, delay=0.002):``

    The namespaces must exist.  ``counts`` holds, per direction, the frames forwarded and
    dropped.  :class:`LinkRefused` when a step is refused (the caller skips with its reason).
    """

    def __init__(self, ends, loss=0.0, delay=0.0, seed=0):
        if len(ends) != 2:
            raise ValueError(f'a link has two ends, got {len(ends)}')
        if not 0.0 <= loss < 1.0 or delay < 0.0:
            raise ValueError(f'loss must be in [0, 1) and delay >= 0; got {loss!r}, {delay!r}')
        self.ends = dict(ends)
        self.loss, self.delay = float(loss), float(delay)
        self._random = random.Random(seed)
        self._fds = []
        self._threads = []
        self._stop = threading.Event()
        self._down_until = 0.0
        self.counts = {}

    def drop_all(self, seconds):
        """Lose every frame, both ways, for the next ``seconds`` (an outage of the link)."""
        self._down_until = time.monotonic() + float(seconds)

    def __enter__(self):
        try:
            for ns, (dev, _addr) in self.ends.items():
                self._fds.append(_attach(dev))
            for ns, (dev, addr) in self.ends.items():
                _ip('link', 'set', dev, 'netns', ns)
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
                _ip('-n', ns, 'addr', 'add', addr, 'dev', dev)
                _ip('-n', ns, 'link', 'set', dev, 'multicast', 'on', 'up')
                _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)
        except BaseException:
            self._close()
            raise
        (dev_a, _), (dev_b, _) = self.ends.values()
        a, b = self._fds
        for src, dst, name in ((a, b, f'{dev_a}->{dev_b}'), (b, a, f'{dev_b}->{dev_a}')):
            self.counts[name] = {'forwarded': 0, 'dropped': 0}
            thread = threading.Thread(target=self._forward, args=(src, dst, self.counts[name]),
                                      name=f'link {name}', daemon=True)
            self._threads.append(thread)
            thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._close()

    def _close(self):
        for fd in self._fds:
            os.close(fd)
        self._fds = []

    def _forward(self, src, dst, counts):
        pending = []            # (due, sequence, frame): handed on in order of arrival
        sequence = 0
        while not self._stop.is_set():
            wait = 0.1 if not pending else max(0.0, pending[0][0] - time.monotonic())
            ready, _, _ = select.select([src], [], [], wait)
            if ready:
                while True:
                    try:
                        frame = os.read(src, _FRAME)
                    except BlockingIOError:
                        break
                    except OSError as exc:      # the device went with its namespace
                        if exc.errno in (errno.EBADFD, errno.EIO, errno.ENODEV):
                            return
                        raise
                    if self._random.random() < self.loss or time.monotonic() < self._down_until:
                        counts['dropped'] += 1
                        continue
                    heapq.heappush(pending, (time.monotonic() + self.delay, sequence, frame))
                    sequence += 1
            now = time.monotonic()
            while pending and pending[0][0] <= now:
                _, _, frame = heapq.heappop(pending)
                try:
                    os.write(dst, frame)
                    counts['forwarded'] += 1
                except OSError as exc:
                    if exc.errno in (errno.EBADFD, errno.EIO, errno.ENODEV):
                        return
                    counts['dropped'] += 1      # the other end's queue is full: a lost frame
