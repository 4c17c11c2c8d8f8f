"""`legged-cmorl explore [RUN_DIR ...]`: open the preference explorer (no RUN_DIR: the shipped policy)."""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco: the side view renders headlessly

from legged_cmorl.argtypes import port, positive_float, seed  # noqa: E402 (stdlib only: mujoco is not imported)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="*", metavar="RUN_DIR",
                        help="run folder(s) or checkpoint file(s); several: pick one on the page "
                             "(default: the policy shipped for --task)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1, this machine only; 0.0.0.0 shares the session "
                             "on the network, with no authentication)")
    parser.add_argument("--port", type=port, default=8080, help="port (default 8080; 0 picks a free one)")
    parser.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                        help="also accept websocket connections from pages of this origin, e.g. "
                             "http://robot-pc:8080 when the page is opened under another name (repeatable; '*': any "
                             "origin, which lets every web page the browser visits drive the session; "
                             "docs/security.md)")
    parser.add_argument("--task", default=None,
                        help="without RUN_DIR: whose shipped policy to load (default quadruped); with RUN_DIRs: "
                             "refuse runs of another task")
    parser.add_argument("--robots", type=int, default=1, choices=(1, 2, 3), help="robots side by side at start")
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument("--record-dir", type=Path, default=Path("recordings"),
                        help="where 'Save recording' writes videos (default ./recordings)")
    parser.add_argument("--record-seconds", type=positive_float, default=10.0, help="longest recording kept (s)")
    parser.add_argument("--render-hz", type=positive_float, default=10.0, help="rate of the server-rendered side view")


def check_bindable(host: str, port: int) -> None:
    """Bind (and release) `host:port` once: OSError, with the system's reason, when the explorer could not serve
    there (an address of another machine, a host name that does not resolve, a port in use)."""
    family, kind, proto, _, address = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM)[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will: a TIME_WAIT port is free
        probe.bind(address)


def main(args: argparse.Namespace) -> int:
    from .runs import ExplorerError, load_run, load_runs

    try:
        from legged_cmorl.envs import list_tasks

        known = list_tasks()
        if args.runs:
            runs = load_runs(args.runs, known)
            if args.task is not None:
                other = [r for r in runs if r.task != args.task]
                if other:
                    raise ExplorerError(f"{other[0].path}: task: expected {args.task!r} (--task), "
                                        f"got {other[0].task!r}")
        else:
            from legged_cmorl.policy import shipped_policy_dir

            try:
                folder = shipped_policy_dir(args.task or "quadruped")
            except Exception as exc:
                raise ExplorerError(str(exc)) from exc
            runs = [load_run(folder, known)]
    except ExplorerError as exc:
        print(f"legged-cmorl explore: {exc}", file=sys.stderr)
        return 2

    from .app import AppConfig, ExplorerApp

    config = AppConfig(host=args.host, port=args.port, lanes=args.robots, seed=args.seed,
                       record_dir=args.record_dir, record_seconds=args.record_seconds, render_hz=args.render_hz,
                       allowed_origins=tuple(args.allow_origin))
    try:
        check_bindable(args.host, args.port)  # viser would retry other ports, or hang, instead of failing
        app = ExplorerApp(runs, config)
    except OSError as exc:  # port taken, address not available, unknown host name
        print(f"legged-cmorl explore: cannot serve on {args.host}:{args.port} ({exc})", file=sys.stderr)
        return 2
    app.start()
    print(f"legged-cmorl explore: serving {', '.join(r.name for r in runs)} at {app.url}  (Ctrl-C to stop)",
          flush=True)
    try:
        while True:
            time.sleep(1.0)
    finally:
        app.stop()
