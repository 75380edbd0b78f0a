#!/usr/bin/env python3
# SPDX-License-Identifier: BSD-3-Clause
"""ballchain_view's HTTP server against hostile clients (ctest label "view",
docs/view.md, "Connections and the Host check"). Starts the real
ballchain_view (LCM over memq://: no network, no namespace) and talks to it
over loopback TCP.

  view_http_guard.py slots VIEW_EXE SETUP
      48 half-open connections (a partial request head, some trickled a byte
      at a time) that reconnect as soon as the view closes them; 32 event
      streams (the view takes 24); then both: >= 95 % of the page requests
      made meanwhile (GET / and /scene.json) must be served within 2 s.
  view_http_guard.py host VIEW_EXE SETUP
      only this machine's names for the view's socket are served (DNS
      rebinding): a foreign Host, no Host, another port -> 403; 127.0.0.1,
      localhost, [::1] and the bound address with the port -> 200; also on a
      socket handed in with --listen-fd (bound to 127.0.0.2).
"""
import re
import select
import socket
import statistics
import subprocess
import sys
import threading
import time

HALF_OPEN_CLIENTS = 48
STREAMS = 32  # as many as the view has connections: the page must still load
PHASE_S = 3.0
PAGE_CLIENTS, PAGE_INTERVAL_S = 4, 0.05  # a page's worth of parallel loads, 80 requests/s
PAGE_TIMEOUT_S = 2.0
# With the fix a page request waits in the kernel's accept queue behind at
# most the 48 half-open connections, which the view cuts after 100 ms when
# its slots are full: 32 (or the 8 beside 24 streams) per 100 ms, so <= 0.6 s,
# under the 2 s a request may take. Every request should be served; 5 % is
# room for a machine loaded by other tests and builds. The unfixed view
# serves none: the slots are full and a request is refused (503) at once.
MIN_SERVED_FRACTION = 0.95
PARTIAL_HEAD = b'GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: '

failures = 0


def check(ok, what):
    global failures
    print(f'{"ok  " if ok else "FAIL"} {what}', flush=True)
    if not ok:
        failures += 1


class View:
    """ballchain_view running on a loopback port (or on `listen_socket`)."""

    def __init__(self, exe, setup, listen_socket=None):
        listen = ['--listen-fd', str(listen_socket.fileno())] if listen_socket else ['--port', '0']
        self.process = subprocess.Popen([exe, '--setup', setup, '--lcm-url', 'memq://', *listen],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                        pass_fds=[listen_socket.fileno()] if listen_socket else [])
        line = self.process.stdout.readline().strip()
        match = re.fullmatch(r'view: http://(.+):(\d+)/', line)
        if not match:
            self.process.kill()
            sys.exit(f'view_http_guard: ballchain_view did not start: "{line}" {self.process.stderr.read().strip()}')
        self.host, self.port = match.group(1), int(match.group(2))

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.process.send_signal(2)  # SIGINT: a clean stop, its summary on stderr
        try:
            _, err = self.process.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            _, err = self.process.communicate()
        check(self.process.returncode == 0, f'ballchain_view stops cleanly (exit {self.process.returncode})')
        print(f'     {err.strip().splitlines()[-1] if err.strip() else "(no summary)"}')


def send_request(sock, path, host, version='HTTP/1.1'):
    host_line = f'Host: {host}\r\n' if host is not None else ''
    sock.sendall(f'GET {path} {version}\r\n{host_line}Connection: close\r\n\r\n'.encode())


def read_head(sock, deadline):
    """The response's status code, its head and what came after it."""
    data = b''
    while b'\r\n\r\n' not in data:
        sock.settimeout(max(deadline - time.monotonic(), 0.001))
        chunk = sock.recv(65536)
        if not chunk:
            break
        data += chunk
    head, _, rest = data.partition(b'\r\n\r\n')
    match = re.match(rb'HTTP/1\.[01] (\d{3})', head)
    return (int(match.group(1)) if match else 0), head.decode(errors='replace'), rest


def get(port, path, host, version='HTTP/1.1', address='127.0.0.1'):
    """(status, body, whole) of a GET read to its end or for 2 s; host None sends no Host."""
    deadline = time.monotonic() + PAGE_TIMEOUT_S
    with socket.create_connection((address, port), timeout=PAGE_TIMEOUT_S) as sock:
        send_request(sock, path, host, version)
        status, head, body = read_head(sock, deadline)
        try:
            while chunk := sock.recv(65536):
                body += chunk
                sock.settimeout(max(deadline - time.monotonic(), 0.001))
        except socket.timeout:
            return status, body, False
    length = re.search(r'(?im)^content-length: *(\d+)', head)
    return status, body, length is not None and len(body) == int(length.group(1))


class HalfOpenClients:
    """Clients that connect, send part of a request head (every other one
    then a byte each 100 ms, the rest nothing more) and connect again as soon
    as the view closes the connection."""

    def __init__(self, port, count):
        self.port, self.stop, self.connects = port, threading.Event(), 0
        self.lock = threading.Lock()
        self.threads = [threading.Thread(target=self.run, args=(i % 2 == 0,), daemon=True) for i in range(count)]
        for t in self.threads:
            t.start()

    def run(self, trickle):
        while not self.stop.is_set():
            try:
                with socket.create_connection(('127.0.0.1', self.port), timeout=5) as sock:
                    sock.sendall(PARTIAL_HEAD)
                    with self.lock:
                        self.connects += 1
                    self.hold(sock, trickle)
            except OSError:
                time.sleep(0.01)  # refused or reset: at once again, without spinning

    def hold(self, sock, trickle):
        sock.settimeout(0.1)
        while not self.stop.is_set():
            try:
                if not sock.recv(4096):
                    return  # closed by the view
            except socket.timeout:
                if trickle:
                    sock.sendall(b'x')

    def close(self):
        """Stops them; how often they connected."""
        self.stop.set()
        for t in self.threads:
            t.join()
        return self.connects


class EventStreams:
    """`count` open GET /events, drained; how many the view accepted (200)."""

    def __init__(self, port, count):
        self.sockets, self.accepted, self.stop = [], 0, threading.Event()
        for _ in range(count):
            sock = socket.create_connection(('127.0.0.1', port), timeout=PAGE_TIMEOUT_S)
            send_request(sock, '/events', f'127.0.0.1:{port}')
            status, _, _ = read_head(sock, time.monotonic() + PAGE_TIMEOUT_S)
            self.accepted += status == 200
            self.sockets.append(sock)
        self.drainer = threading.Thread(target=self.drain, daemon=True)
        self.drainer.start()

    def drain(self):  # a browser reads its stream: the view must not drop it for being slow
        while not self.stop.is_set():
            readable, _, _ = select.select(self.sockets, [], [], 0.1)
            for sock in readable:
                try:
                    sock.recv(65536)
                except OSError:
                    pass

    def close(self):
        self.stop.set()
        self.drainer.join()
        for sock in self.sockets:
            sock.close()


def page_requests(port, seconds):
    """GET / and /scene.json from PAGE_CLIENTS clients, each one every
    PAGE_INTERVAL_S (or at once after a slower one), for `seconds`: (served,
    made, latencies of the served in s). Paced, so that a quick 503 does not
    make more requests than a slow 200."""
    results = []
    lock = threading.Lock()

    def worker():
        paths, next_start = ['/', '/scene.json'], time.monotonic()
        end = next_start + seconds
        while next_start < end:
            time.sleep(max(next_start - time.monotonic(), 0))
            started = time.monotonic()
            next_start = started + PAGE_INTERVAL_S
            try:
                status, _, whole = get(port, paths[len(results) % 2], f'127.0.0.1:{port}')
            except OSError:
                status, whole = 0, False
            with lock:
                results.append((status == 200 and whole, time.monotonic() - started))

    threads = [threading.Thread(target=worker) for _ in range(PAGE_CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    served = [latency for ok, latency in results if ok]
    return len(served), len(results), served


def check_served(what, served, made, latencies):
    fraction = served / made if made else 0
    spread = f', latency median {statistics.median(latencies) * 1e3:.0f} ms, max {max(latencies) * 1e3:.0f} ms' \
        if latencies else ''
    check(fraction >= MIN_SERVED_FRACTION,
          f'{what}: {served} of {made} page requests served ({100 * fraction:.1f} %, '
          f'at least {100 * MIN_SERVED_FRACTION:.0f} %){spread}')


def slots(exe, setup):
    half_open = f'{HALF_OPEN_CLIENTS} reconnecting half-open connections'
    with View(exe, setup) as view:
        check_served('idle view', *page_requests(view.port, 1.0))
        attackers = HalfOpenClients(view.port, HALF_OPEN_CLIENTS)
        time.sleep(0.5)  # they take every slot
        check_served(f'beside {half_open}', *page_requests(view.port, PHASE_S))
        connects = attackers.close()
        streams = EventStreams(view.port, STREAMS)
        check(0 < streams.accepted < STREAMS,
              f'{streams.accepted} of {STREAMS} event streams accepted: some connections stay for files')
        check_served(f'beside {streams.accepted} event streams', *page_requests(view.port, PHASE_S))
        attackers = HalfOpenClients(view.port, HALF_OPEN_CLIENTS)
        time.sleep(0.5)
        check_served(f'beside {streams.accepted} event streams and {half_open}', *page_requests(view.port, PHASE_S))
        connects += attackers.close()
        streams.close()
        print(f'     the half-open clients connected {connects} times')


def check_forbidden(port, host, path='/scene.json', version='HTTP/1.1'):  # host None: no Host header
    status, body, _ = get(port, path, host, version)
    text = body.decode(errors='replace')
    check(status == 403 and text.count('\n') == 1 and 'Host' in text,
          f'{version} {path} with {"no Host" if host is None else "Host: " + host} -> {status} {text[:100].strip()!r}')


def check_allowed(port, host, path='/scene.json', address='127.0.0.1'):
    if path == '/events':
        with socket.create_connection((address, port), timeout=PAGE_TIMEOUT_S) as sock:
            send_request(sock, path, host)
            status, head, _ = read_head(sock, time.monotonic() + PAGE_TIMEOUT_S)
        ok = status == 200 and 'text/event-stream' in head
    else:
        status, _, whole = get(port, path, host, address=address)
        ok = status == 200 and whole
    check(ok, f'GET {path} with Host: {host} -> {status}')


def host(exe, setup):
    with View(exe, setup) as view:
        port = view.port
        other = port + 1 if port < 65535 else port - 1
        for name in (f'evil.example:{port}', None, f'127.0.0.1:{other}', '127.0.0.1', f'localhost:{port}.evil.example',
                     f'127.0.0.1:{port}@evil.example', ''):
            check_forbidden(port, name)
        check_forbidden(port, f'evil.example:{port}', '/events')
        check_forbidden(port, f'evil.example:{port}', '/')
        check_forbidden(port, None, '/', 'HTTP/1.0')
        for name in (f'127.0.0.1:{port}', f'localhost:{port}', f'[::1]:{port}', f'LocalHost:{port}'):
            check_allowed(port, name)
        check_allowed(port, f'127.0.0.1:{port}', '/')
        check_allowed(port, f'localhost:{port}', '/events')
    # A socket bound elsewhere (as scripts/demo.sh does): its port is the one the view learns with getsockname().
    listener = socket.socket()
    listener.bind(('127.0.0.2', 0))
    listener.listen()
    with View(exe, setup, listener) as view:
        port = listener.getsockname()[1]
        check((view.host, view.port) == ('127.0.0.2', port),
              f'--listen-fd: the view prints the socket\'s address ({view.host}:{view.port}, bound 127.0.0.2:{port})')
        check_allowed(port, f'127.0.0.2:{port}', address='127.0.0.2')
        check_allowed(port, f'localhost:{port}', address='127.0.0.2')
        status, _, _ = get(port, '/scene.json', f'127.0.0.2:{port + 1}', address='127.0.0.2')
        check(status == 403, f'--listen-fd: Host: 127.0.0.2:{port + 1} -> {status}')
    listener.close()


def main():
    if len(sys.argv) != 4 or sys.argv[1] not in ('slots', 'host'):
        sys.exit('usage: view_http_guard.py slots|host VIEW_EXE SETUP')
    started = time.monotonic()
    {'slots': slots, 'host': host}[sys.argv[1]](sys.argv[2], sys.argv[3])
    print(f'view_http_guard {sys.argv[1]}: {failures} failure(s), {time.monotonic() - started:.1f} s')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
