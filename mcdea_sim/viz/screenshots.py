"""Screenshots of a recording as the installed Rerun viewer draws it.

``python -m mcdea_sim.viz.screenshots FILE.rrd OUT_DIR`` starts the native
viewer (``rerun --renderer vulkan``; it needs a display: run it under
``xvfb-run``, as ``scripts/screenshots.sh`` does), opens the file, puts the
time cursor at the end of the blueprint's timeline and has the viewer save
a PNG of the whole window (``viewer.png``) and of each view
(``NN_<view name>.png``, each maximized in the window as its maximize
button does) through its control API (:class:`rerun.experimental.ViewerClient`). ``views.json`` lists every view
with its class, origin, file and the problems the viewer reported for it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

#: window size of the viewer, logical points
WINDOW = (1600, 1000)
#: how long the viewer may take to start and to load a file, s
START_TIMEOUT_S = 60.0
#: the viewer draws a few frames after a change before a screenshot shows it, s
SETTLE_S = 1.5
#: its start-up notices fade out after a few seconds; the first screenshot waits for that, s
NOTICES_S = 6.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_").lower()[:48] or "view"


def _wait(what: str, predicate, timeout_s: float = START_TIMEOUT_S, every_s: float = 0.25):
    deadline = time.monotonic() + timeout_s
    last_error = None
    while time.monotonic() < deadline:
        try:
            result = predicate()
        except RuntimeError as exc:
            if "exited" in str(exc):
                raise
            last_error = exc
            result = None
        except Exception as exc:  # noqa: BLE001 -- the viewer is still starting
            last_error = exc
            result = None
        if result:
            return result
        time.sleep(every_s)
    raise TimeoutError(f"viewer: timed out waiting for {what} ({last_error})")


def _retry(call, *args, tries: int = 4, **kwargs):
    """A viewer request, again after a timeout: a software renderer on a busy
    machine can take longer than the client's 15 s to paint a frame."""
    for attempt in range(tries):
        try:
            return call(*args, **kwargs)
        except TimeoutError:
            if attempt == tries - 1:
                raise
            time.sleep(SETTLE_S)
    return None


def capture(rrd: str | Path, out_dir: str | Path, *, window: tuple[int, int] = WINDOW,
            executable: str | None = None, log_path: str | Path | None = None,
            wait_s: float = NOTICES_S) -> dict:
    """Open ``rrd`` in a new native viewer and save its screenshots in
    ``out_dir``; returns the manifest also written to ``views.json``.
    ``wait_s``: seconds between the file having loaded and the first
    screenshot (a long recording takes the software renderer a while to
    draw every view)."""
    from rerun.experimental import ViewerClient

    rrd = Path(rrd).resolve()
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    if not rrd.is_file():
        raise FileNotFoundError(f"{rrd}: no such file")
    if not os.environ.get("DISPLAY"):
        raise RuntimeError("no DISPLAY: run under xvfb-run (scripts/screenshots.sh does)")
    port = free_port()
    exe = executable or str(Path(sys.executable).with_name("rerun"))
    log = open(log_path or out_dir / "viewer.log", "w")   # noqa: SIM115 -- closed below
    env = dict(os.environ, RERUN_ANALYTICS="0")
    proc = subprocess.Popen([exe, "--renderer", "vulkan", "--port", str(port), "--hide-welcome-screen",
                             "--window-size", f"{window[0]}x{window[1]}"],
                            stdout=log, stderr=subprocess.STDOUT, env=env)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    try:

        def connect():
            if proc.poll() is not None:
                raise RuntimeError(f"the viewer exited with code {proc.returncode}, see {log.name}")
            client = ViewerClient(url)
            client.get_state()
            return client

        client = _wait("the viewer to start", connect)
        opened = client.open(str(rrd))
        store_id = opened.store_ids[0]

        def loaded():
            state = client.get_state()
            return state if not state.loading and state.recordings else None

        state = _wait("the file to load", loaded)
        recording = next(r for r in state.recordings if r.store_id == store_id)
        blueprint = client.get_blueprint(store_id=store_id).blueprint
        panel = blueprint.get("/time_panel", {}).get("TimePanelBlueprint", {})
        timeline_name = panel.get("timeline") or recording.current_timeline
        timeline = next(t for t in recording.timelines if t.name == timeline_name)
        # the end of the timeline, paused: the whole run has arrived
        if timeline.time_type == "sequence":
            client.set_time(timeline.name, sequence=int(timeline.end), play_state="paused")
        else:
            client.set_time(timeline.name, duration=int(timeline.end) * 1e-9, play_state="paused")
        time.sleep(max(wait_s, NOTICES_S))
        state = client.get_state()
        _retry(client.save_screenshot, str(out_dir / "viewer.png"))
        views = []
        for k, view in enumerate(sorted(state.views, key=lambda v: _view_order(blueprint, v.view_id))):
            # each view maximized (the button at its top right does the same), so it is shown
            # at the window's size, and in front if it sits in a tab container
            shown = json.loads(json.dumps(blueprint))
            shown.setdefault("/viewport", {}).setdefault("ViewportBlueprint", {})["maximized"] = view.view_id
            _retry(client.set_blueprint, shown, store_id=store_id)
            time.sleep(SETTLE_S)
            name = f"{k:02d}_{_slug(view.name)}.png"
            _retry(client.save_screenshot, str(out_dir / name), view_id=view.view_id)
            report = next((v for v in _retry(client.get_state).views if v.view_id == view.view_id), view)
            views.append({"file": name, "name": view.name, "class": view.view_class, "origin": view.origin,
                          "reports": [f"{r.severity}: {r.summary}" for r in report.reports]})
        client.set_blueprint(blueprint, store_id=store_id)
        manifest = {"rrd": str(rrd), "viewer_version": state.viewer_version, "timeline": timeline.name,
                    "time_range": [timeline.start, timeline.end], "window": list(window), "views": views}
        (out_dir / "views.json").write_text(json.dumps(manifest, indent=1))
        return manifest
    finally:
        try:
            ViewerClient(url, _pid=proc.pid).quit(timeout=5.0)
        except Exception as exc:  # noqa: BLE001 -- fall back to ending our own process
            print(f"viewer: quit failed ({exc}), terminating it", file=log)
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()


def _view_order(blueprint: dict, view_id: str) -> int:
    """Position of a view in a depth-first walk of the layout (top left first)."""
    order: list[str] = []

    def walk(path: str) -> None:
        container = blueprint.get(path, {}).get("ContainerBlueprint")
        if container is None:
            order.append(path)
            return
        for child in container.get("contents", []):
            walk(child)

    root = blueprint.get("/viewport", {}).get("ViewportBlueprint", {}).get("root_container")
    if root:
        walk(root if root.startswith("/container/") else f"/container/{root}")
    entity = f"/view/{view_id}"
    return order.index(entity) if entity in order else len(order)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rrd", help="the .rrd file")
    parser.add_argument("out_dir", help="where to write the PNGs and views.json")
    parser.add_argument("--window", default=f"{WINDOW[0]}x{WINDOW[1]}", help="viewer window, WxH points")
    parser.add_argument("--wait", type=float, default=NOTICES_S,
                        help="seconds to let the viewer draw before the first screenshot "
                             "(more for a long recording on a software renderer)")
    args = parser.parse_args(argv)
    try:
        width, height = (int(v) for v in args.window.lower().split("x"))
    except ValueError:
        print(f"--window {args.window!r}: expected WxH, e.g. 1600x1000", file=sys.stderr)
        return 2
    if not Path(args.rrd).is_file():
        print(f"{args.rrd}: no such file", file=sys.stderr)
        return 2
    manifest = capture(args.rrd, args.out_dir, window=(width, height), wait_s=args.wait)
    for view in manifest["views"]:
        problems = f"  ({'; '.join(view['reports'])})" if view["reports"] else ""
        print(f"{view['file']}: {view['name']}{problems}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
