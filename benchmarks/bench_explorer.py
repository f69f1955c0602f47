"""Explorer responsiveness, measured as a user meets it: a real server process, a WebSocket client here.

For each dataset the benchmark starts ``fieldscope explore --session S --no-browser`` in a second process,
then, over ``--runs`` fresh connections, measures

* **first frame** — seconds from opening the socket (and asking for a ``--size``² view) to the first frame;
* **interactive** — while a scripted orbit drags the view (pointer moves at 30 Hz for ``--orbit`` seconds):
  the median server render time of the small frames and the median gap between frames arriving here
  (the viewer sizes interactive frames, at most 256², to take about 0.2 s);
* **converged** — seconds from releasing the pointer to the converged full-size PNG.

Datasets: a grid demo (``marschner_lobb``, 128³) and 1 M SPH particles (the ``bubble`` demo with
``n = 1 000 000``). Targets on the project's 2-core CPU: first frame ≤ 1 s, interactive frames ≤ 0.3 s,
converged ≤ 30 s for 1 M particles at 512×512; the table prints each median against its target.

    python benchmarks/bench_explorer.py [--runs 3] [--size 512] [--orbit 4] [--n 1000000] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from fieldscope import DataSource, Scene
from fieldscope.app.protocol import unpack_frame

TARGETS = {"first frame": 1.0, "interactive render": 0.3, "interactive gap": 0.3, "converged": 30.0}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(scene: Scene, device: str) -> tuple[subprocess.Popen, str, Path]:
    """``fieldscope explore`` on ``scene`` in its own process; waits until it accepts connections. Returns
    the process, the socket's address (with the token the server printed) and the session file."""
    session = Path(tempfile.mkdtemp()) / "session.json"
    scene.save(session)
    port = free_port()
    cmd = [sys.executable, "-m", "fieldscope.cli", "explore", "--session", str(session), "--port", str(port)]
    proc = subprocess.Popen([*cmd, "--no-browser", "--device", device], stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()  # the address line (with the token): the field is loaded
    token = re.search(r"token=([A-Za-z0-9_-]+)", line)
    ws_url = f"ws://127.0.0.1:{port}/ws" + (f"?token={token.group(1)}" if token else "")
    deadline = time.monotonic() + 120
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return proc, ws_url, session
        except OSError:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("the explorer did not start") from None
            time.sleep(0.1)


def one_run(ws_url: str, size: int, orbit_seconds: float) -> dict:
    """One connection: first frame, a scripted orbit, then the wait for the converged image."""
    from websockets.sync.client import connect

    frames = []  # (arrival time, header)
    t0 = time.perf_counter()
    with connect(ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "resize", "width": size, "height": size}))

        def next_frame() -> dict:
            while True:
                message = ws.recv()
                if isinstance(message, bytes):
                    header, _ = unpack_frame(message)
                    frames.append((time.perf_counter(), header))
                    return header

        next_frame()
        first = time.perf_counter() - t0
        while not frames[-1][1]["converged"]:  # start the orbit from a still, converged view
            next_frame()

        def drag():
            def event(kind, x):
                ws.send(json.dumps({"type": "interaction", "event": {"type": kind, "x": x, "y": 0.5}}))

            event("LeftButtonPress", 0.5)
            start = time.perf_counter()
            while (t := time.perf_counter() - start) < orbit_seconds:
                event("MouseMove", 0.5 + 0.25 * math.sin(2 * math.pi * t / orbit_seconds))
                time.sleep(1 / 30)
            event("LeftButtonRelease", 0.5)

        mark = len(frames)
        dragger = threading.Thread(target=drag)
        t_orbit = time.perf_counter()
        dragger.start()
        while dragger.is_alive():
            next_frame()
        released = time.perf_counter()
        while not (frames[-1][1]["converged"] and frames[-1][0] > released):
            next_frame()
        converged = frames[-1][0] - released
    during = [(t, h) for t, h in frames[mark:] if t_orbit <= t <= released and h["format"] == "jpeg"]
    small = [h for _, h in during if h["width"] * h["height"] <= 256 * 256]
    gaps = [b[0] - a[0] for a, b in zip(during, during[1:], strict=False)]
    return {
        "first frame": first,
        "interactive render": statistics.median(h["ms"] for h in small) / 1000 if small else math.nan,
        "interactive gap": statistics.median(gaps) if gaps else math.nan,
        "interactive frames": len(during),
        "interactive side": statistics.median(h["width"] for h in small) if small else 0,
        "converged": converged,
        "renderer": frames[-1][1]["renderer"],
        "device": frames[-1][1]["device"],
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3, help="connections per dataset (medians reported)")
    p.add_argument("--size", type=int, default=512, help="view side in pixels (default 512)")
    p.add_argument("--orbit", type=float, default=4.0, help="seconds of scripted orbit (default 4)")
    p.add_argument("--n", type=int, default=1_000_000, help="SPH particles (default 1 000 000)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda:N")
    p.add_argument("--only", choices=["grid", "sph"], help="one dataset only")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)

    datasets = {
        "grid": Scene(data=DataSource(demo="marschner_lobb")),
        "sph": Scene(data=DataSource(demo="bubble", options={"n": a.n})),
    }
    results = {}
    for name, scene in datasets.items():
        if a.only and name != a.only:
            continue
        proc, ws_url, _ = start_server(scene, a.device)
        try:
            runs = [one_run(ws_url, a.size, a.orbit) for _ in range(a.runs)]
        finally:
            proc.terminate()
            proc.wait(10)
        keys = ("first frame", "interactive render", "interactive gap", "converged")
        results[name] = {
            **{k: statistics.median(r[k] for r in runs) for k in keys},
            "all": runs,
            "renderer": runs[-1]["renderer"],
            "device": runs[-1]["device"],
        }
    if a.json:
        print(json.dumps(results))
        return results
    label = {"grid": "grid (marschner_lobb 128³)", "sph": f"SPH ({a.n:,} particles, bubble)"}
    print(f"explorer over a WebSocket, {a.size}×{a.size}, medians of {a.runs} connections")
    print(f"{'dataset':34s} {'metric':20s} {'median s':>9s} {'runs (s)':>24s} {'target s':>9s} {'/ target':>9s}")
    for name, r in results.items():
        for k in ("first frame", "interactive render", "interactive gap", "converged"):
            values = " ".join(f"{run[k]:.2f}" for run in r["all"])
            print(f"{label[name]:34s} {k:20s} {r[k]:9.3f} {values:>24s} {TARGETS[k]:9.1f} {r[k] / TARGETS[k]:9.2f}")
        sides = "/".join(f"{run['interactive side']:.0f}" for run in r["all"])
        print(f"{'':34s} interactive frames {sides} px wide; final renderer {r['renderer']} on {r['device']}")
    return results


if __name__ == "__main__":
    main()
