"""``footstep up``: a router and the four services as separate processes on loopback, kept alive.

It waits until every service's liveliness token is up, says which are up, restarts a service that dies
(and says so): at once after a single exit, then after a backoff that doubles from 0.5 s to 30 s while it
keeps dying (reset once it has run 60 s), naming the last error line of a crash-looping service. It stops
everything it started on Ctrl-C, SIGTERM, SIGHUP or its own failure (and children get SIGTERM if the
launcher itself is killed). With ``--rerun save FILE`` it also runs a headless Rerun gRPC proxy that writes
FILE, so all services record into one file.
"""
from __future__ import annotations

import argparse
import collections
import ctypes
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from common.runtime.client import FootstepClient
from common.runtime.rerun_log import parse_sink, send_blueprint
from common.runtime.router import free_port, wait_port
from common.runtime.zenoh_session import add_session_args, open_session, rerun_spec, session_options

SERVICES = ("params", "terrain", "planner", "step_control")
ROOT = Path(__file__).resolve().parents[2]
BACKOFF_FIRST = 0.5
BACKOFF_MAX = 30.0
HEALTHY_AFTER = 60.0
CRASH_LOOP = 3  # quick exits in a row that make a crash loop worth a message
_ERROR_LINE = re.compile(r"(Error|Exception|CRITICAL|ERROR|FAILED|Traceback|error:)")
_PR_SET_PDEATHSIG = 1
try:
    _prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved here: the child between fork and exec only calls it
except (OSError, AttributeError):
    _prctl = None


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM when the launcher dies, even by SIGKILL (Linux)."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


class Stopped(Exception):
    """A stop signal arrived: unwind so that everything started is stopped."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def stop_on_signals() -> None:
    """SIGINT, SIGTERM and SIGHUP raise Stopped in the main thread once; later ones are ignored while cleaning up."""
    def handler(signum: int, _frame: object) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)
        raise Stopped(signum)

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, handler)


def last_error_line(lines: list[str]) -> str | None:
    """The last line of a child's output that looks like an error (the exception line of a traceback)."""
    for line in reversed(lines):
        line = line.strip()
        if line and _ERROR_LINE.search(line) and not line.startswith("Traceback"):
            return line[:300]
    return None


def connect_endpoint(listen: str) -> str:
    """Where local processes reach a router listening on ``listen`` (loopback for an any-address listener)."""
    proto, _, addr = listen.partition("/")
    host, _, port = addr.rpartition(":")
    return f"{proto}/127.0.0.1:{port}" if host in ("0.0.0.0", "[::]", "") else listen


def rerun_binary() -> str | None:
    """The real rerun CLI binary (not the Python shim, which leaves an orphan on SIGTERM)."""
    try:
        import rerun_cli  # type: ignore
        p = Path(rerun_cli.__file__).parent / "rerun"
        if p.exists():
            return str(p)
    except ImportError:
        pass
    return shutil.which("rerun")


@dataclass
class Child:
    """A process the launcher owns and restarts."""

    name: str
    args: list[str]
    proc: subprocess.Popen | None = None
    restarts: int = 0
    log_path: Path | None = None
    started: float = field(default_factory=time.monotonic)
    backoff: float = BACKOFF_FIRST
    quick_exits: int = 0
    restart_at: float | None = None
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=200))
    spawned_at: list[float] = field(default_factory=list)

    def recent_output(self) -> list[str]:
        """The child's last output lines (from its log file when it has one)."""
        if self.log_path is not None and self.log_path.exists():
            with open(self.log_path, "rb") as f:
                f.seek(max(0, self.log_path.stat().st_size - 32768))
                return f.read().decode(errors="replace").splitlines()[-200:]
        return list(self.tail)


class Launcher:
    """Starts, watches and stops the router, the services and helpers such as the simulated sensor."""

    def __init__(self, namespace: str = "footstep", listen: str | None = None, rerun: str = "off",
                 state_dir: str | None = None, log_dir: str | None = None, extra_env: dict[str, str] | None = None,
                 say: Callable[[str], None] = print, secure: str | None = None,
                 router_connect: list[str] | None = None):
        self.ns = namespace
        secure = secure or _secure_default
        self.secure = Path(secure).resolve() if secure else None
        self.remote = list(router_connect or [])  # services against these routers; no router of our own
        self.endpoint = self.remote[0] if self.remote else listen or f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_port()}"
        self.say = say
        self.state_dir = state_dir
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = dict(os.environ)
        self.env["PYTHONPATH"] = str(ROOT) + os.pathsep + self.env.get("PYTHONPATH", "")
        self.env["PYTHONUNBUFFERED"] = "1"
        if state_dir:
            self.env["FOOTSTEP_STATE_DIR"] = state_dir
        self.env.update(extra_env or {})
        self.children: dict[str, Child] = {}
        self.rerun_proc: subprocess.Popen | None = None
        self.recording: str | None = None
        self.rerun_arg = self._rerun_sink(rerun)
        self._stop = threading.Event()
        self._watch: threading.Thread | None = None
        self._lock = threading.Lock()
        self.healthy_after = HEALTHY_AFTER

    def _rerun_sink(self, spec: str) -> str:
        try:
            kind, arg = parse_sink(spec)
        except ValueError as e:
            raise SystemExit(f"footstep: {e}") from None
        if kind == "connect":
            send_blueprint(arg, self.ns)
        if kind != "save":
            return spec if kind != "off" else "off"
        binary = rerun_binary()
        if binary is None:
            raise SystemExit("footstep up: --rerun save needs the rerun CLI (pip install rerun-sdk)")
        port = free_port()
        self.recording = str(Path(arg).resolve())
        self._rerun_binary = binary
        self._raw_recording = self.recording + ".partial"
        self.rerun_proc = subprocess.Popen([binary, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                                            "--save", self._raw_recording], stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL, start_new_session=True,
                                           preexec_fn=_die_with_parent)
        wait_port(port, 15.0)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        send_blueprint(url, self.ns)
        return f"connect {url}"

    def common_flags(self) -> list[str]:
        connect = [f for ep in self.remote for f in ("--connect", ep)] or ["--connect", connect_endpoint(self.endpoint)]
        return [*connect, "--namespace", self.ns, "--rerun", *self.rerun_arg.split(" ", 1)]

    def identity_flags(self, name: str) -> list[str]:
        """``--zenoh-config DIR/NAME.json5`` when secured: each process runs under its own certificate."""
        identity = "robot" if name == "sim-sensor" else name
        return ["--zenoh-config", str(self.secure / f"{identity}.json5")] if self.secure else []

    def add(self, name: str, module_args: list[str]) -> Child:
        """Start ``python -m ...`` as a child that is restarted when it dies."""
        child = Child(name, [*module_args, *self.identity_flags(name)])
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            child.log_path = self.log_dir / f"{name}.log"
        self.children[name] = child
        self._spawn(child)
        return child

    def _spawn(self, child: Child) -> None:
        out = open(child.log_path, "ab") if child.log_path else subprocess.PIPE
        child.proc = subprocess.Popen([sys.executable, *child.args], cwd=ROOT, env=self.env, stdout=out,
                                      stderr=subprocess.STDOUT, start_new_session=True,
                                      preexec_fn=_die_with_parent)
        child.started = time.monotonic()
        child.spawned_at.append(time.time())
        if out is subprocess.PIPE:
            threading.Thread(target=_drain, args=(child.proc, child.tail), name=f"out-{child.name}",
                             daemon=True).start()
        else:
            out.close()

    def start(self, ros2: list[str] | None = None) -> None:
        """The router (unless the services use a remote one), then the four services; with ``ros2`` (its extra
        flags) the ROS 2 gateway too."""
        if not self.remote:
            host_port = self.endpoint.split("/", 1)[1]
            self.add("router", ["-m", "common.runtime.router", "--listen", self.endpoint])
            wait_port(int(host_port.rsplit(":", 1)[1]), 15.0, host_port.rsplit(":", 1)[0])
        for name in SERVICES:
            self.add(name, ["-m", f"services.{name}", *self.common_flags()])
        if ros2 is not None:
            self.add("ros2", ["-m", "services.ros2", *self.common_flags(), *ros2])
        self.watch()

    def watch(self) -> None:
        """Start restarting children that die (``start`` does it)."""
        if self._watch is None:
            self._watch = threading.Thread(target=self._watchdog, name="launcher-watch", daemon=True)
            self._watch.start()

    @property
    def stopping(self) -> bool:
        """True once ``stop`` began (a signal, or the caller)."""
        return self._stop.is_set()

    def wait_ready(self, timeout: float = 60.0) -> list[str]:
        """Wait for every service's liveliness token; returns the missing ones (empty when all are up)."""
        opts = session_options(connect=self.remote or connect_endpoint(self.endpoint), mode="client",
                               namespace=self.ns)
        opts.zenoh_config = str(self.secure / "operator.json5") if self.secure else None
        session = open_session(opts)
        try:
            wanted = [*SERVICES, *(["ros2"] if "ros2" in self.children else [])]
            return FootstepClient(session, self.ns).wait_for(wanted, timeout, self._stop)
        finally:
            session.close()

    def _watchdog(self) -> None:
        while not self._stop.wait(0.1):
            with self._lock:
                for child in list(self.children.values()):
                    if not self._stop.is_set():
                        self._check(child)

    def _check(self, child: Child) -> None:
        """Schedule the restart of a child that exited (with backoff), or restart it once its time has come."""
        now = time.monotonic()
        if child.restart_at is not None:
            if now >= child.restart_at:
                child.restart_at = None
                child.restarts += 1
                self._spawn(child)
            return
        if child.proc is None or child.proc.poll() is None:
            return
        code = child.proc.returncode
        ran = now - child.started
        if ran >= self.healthy_after:
            child.backoff, child.quick_exits = BACKOFF_FIRST, 0
        if child.quick_exits == 0:  # one crash after a healthy run: back at once (a kill -9 costs no wait)
            delay = 0.0
        else:
            delay = child.backoff
            child.backoff = min(child.backoff * 2.0, BACKOFF_MAX)
        child.quick_exits += 1
        child.restart_at = now + delay
        loop = ""
        if child.quick_exits >= CRASH_LOOP:
            err = last_error_line(child.recent_output())
            where = f" (log: {child.log_path})" if child.log_path else ""
            loop = (f"; it is crash-looping ({child.quick_exits} exits, each within {self.healthy_after:g} s of its "
                    f"start), last error: {err or 'none printed'}{where}")
        self.say(f"footstep up: {child.name} exited with code {code}; restarting it in {delay:g} s "
                 f"(restart {child.restarts + 1}){loop}")

    def stop(self) -> None:
        """SIGTERM every child (services first, the router last), SIGKILL what does not exit."""
        self._stop.set()
        if self._watch is not None:
            self._watch.join(2.0)
        order = [c for n, c in self.children.items() if n != "router"] + (
            [self.children["router"]] if "router" in self.children else [])
        for c in order:
            if c.proc is not None and c.proc.poll() is None:
                c.proc.send_signal(signal.SIGTERM)
        for c in order:
            if c.proc is not None:
                try:
                    c.proc.wait(8.0)
                except subprocess.TimeoutExpired:
                    c.proc.kill()
                    c.proc.wait(3.0)
        if self.rerun_proc is not None and self.rerun_proc.poll() is None:
            time.sleep(0.5)
            self.rerun_proc.send_signal(signal.SIGINT)
            try:
                self.rerun_proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.rerun_proc.kill()
            self._finish_recording()

    def _finish_recording(self) -> None:
        """The proxy's stream has no footer; re-encode it into a complete .rrd (what ``rerun rrd verify`` wants)."""
        raw = Path(self._raw_recording)
        if not raw.exists():
            return
        r = subprocess.run([self._rerun_binary, "rrd", "optimize", str(raw), "-o", self.recording],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if r.returncode == 0:
            raw.unlink()
        else:
            self.say(f"footstep up: could not finish the recording ({r.stderr.strip()[-200:]}); raw stream in {raw}")

    def pid(self, name: str) -> int | None:
        c = self.children.get(name)
        return c.proc.pid if c and c.proc else None


def _drain(proc: subprocess.Popen, tail: collections.deque) -> None:
    """Keep the last lines of a child's output (for the crash-loop message) without blocking it."""
    try:
        for raw in proc.stdout:
            tail.append(raw.decode(errors="replace").rstrip())
    except (OSError, ValueError):
        pass


_secure_default: str | None = None  # what ``footstep up --secure DIR`` runs under; the demo's launchers stay open


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep up", description="Run a router and the four services on loopback; "
                                                                "restart any that dies; Ctrl-C stops them all.")
    add_session_args(p)
    p.add_argument("--state-dir", default=None, help="durable state of the services (default: ./var)")
    p.add_argument("--log-dir", default=None, help="write each process's output to DIR/NAME.log")
    p.add_argument("--router-connect", action="append", default=[], metavar="ENDPOINT",
                   help="start no router: run the services against the router at ENDPOINT (repeatable), e.g. one "
                        "joined to a mesh with `footstep router --connect` (see docs/deploy.md)")
    p.add_argument("--secure", default=os.environ.get("FOOTSTEP_SECURE"), metavar="DIR",
                   help="run the router (TLS only, access control) and each service under its identity from "
                        "DIR (made by footstep secure init; default: $FOOTSTEP_SECURE); default listen tls/127.0.0.1:7447")
    p.add_argument("--ros2", action="store_true", help="also run the ROS 2 gateway (rmw_zenoh; see docs/ros2.md)")
    p.add_argument("--ros2-domain", type=int, default=None, metavar="ID", help="the gateway's ROS_DOMAIN_ID")
    return p


def check_secure_ros2(directory: Path, domain: int | None) -> None:
    """SystemExit unless ``directory`` holds the gateway's identity and its router lets it reach ROS domain
    ``domain`` (default: the gateway's configured one)."""
    from common.security.zenoh_configs import ros2_domains
    if not (directory / "ros2.json5").exists():
        raise SystemExit(f"footstep up: {directory} has no identity for the ROS 2 gateway (ros2.json5): it was made "
                         f"before the gateway had one; run footstep secure init {directory} --force")
    if domain is None:
        from services.ros2.gateway import GatewayConfig
        domain = GatewayConfig.load().domain
    allowed = ros2_domains(directory / "router.json5")
    if int(domain) not in allowed:
        raise SystemExit(f"footstep up: the router of {directory} lets the gateway reach ROS domain(s) "
                         f"{sorted(allowed) or 'none'}, not {domain}; run footstep secure init {directory} "
                         f"--force --ros2-domain {domain}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.secure:
        if not (Path(args.secure) / "router.json5").exists():
            raise SystemExit(f"footstep up: {args.secure} has no router.json5; run footstep secure init {args.secure}")
        if args.ros2:
            check_secure_ros2(Path(args.secure), args.ros2_domain)
        global _secure_default
        _secure_default = args.secure  # what the Launcher below runs under (the demo's launchers stay open)
        if not args.router_connect:
            args.listen = args.listen or ["tls/127.0.0.1:7447"]
    listen = args.listen[0] if args.listen else "tcp/127.0.0.1:7447"
    if args.router_connect and args.listen:
        raise SystemExit("footstep up: --router-connect runs no router of its own, so it takes no --listen")
    stop_on_signals()
    launcher: Launcher | None = None
    try:
        launcher = Launcher(args.namespace, listen, rerun_spec(args), args.state_dir, args.log_dir,
                            router_connect=args.router_connect)
        launcher.start(ros2=(["--ros2-domain", str(args.ros2_domain)] if args.ros2_domain is not None else [])
                       if args.ros2 else None)
        missing = launcher.wait_ready()
        if missing:
            print(f"footstep up: not up after 60 s: {', '.join(missing)}", file=sys.stderr)
        where = f"router on {launcher.endpoint}" if not launcher.remote else f"remote router {launcher.endpoint}"
        print(f"footstep up: {where}, namespace {args.namespace}; up: "
              f"{', '.join(s for s in launcher.children if s != 'router' and s not in missing)}"
              + (f"; recording to {launcher.recording}" if launcher.recording else ""), flush=True)
        print("footstep up: " + ", ".join(f"{n} pid {launcher.pid(n)}" for n in launcher.children), flush=True)
        print("footstep up: Ctrl-C stops everything", flush=True)
        while True:
            time.sleep(0.5)
    except Stopped as e:
        print(f"footstep up: {e}", flush=True)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)
        print("footstep up: stopping", flush=True)
        if launcher is not None:
            launcher.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
