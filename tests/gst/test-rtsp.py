#!/usr/bin/python3
"""The RTSP pipelines against a real RTSP server on 127.0.0.1 (meson test rtsp-track, rtsp-serve).

    test-rtsp.py track    pipelines/rtsp-server.py serves a live test stream on a free port;
                          pipelines/rtsp-track.sh tracks a bounded number of frames of it (tracks CSV
                          and annotated Matroska file checked frame by frame), then, with RECONNECT,
                          follows the stream through a kill and restart of the server.
    test-rtsp.py serve    pipelines/rtsp-serve.sh serves the annotated video of a black clip on a free
                          port; a client opens it with rtspsrc, counts the frames and finds, on every
                          one, the overlay's discs where the server's tracks CSV puts the points. Then
                          rtsp-serve.sh re-serves a live RTSP stream of rtsp-server.py, tracked.

Every server is started in a process group of its own and stopped (SIGINT, then SIGKILL) whatever
the outcome. Exits 77 (skipped) when gst-rtsp-server's typelib or a GStreamer element it needs is
missing, saying which.
"""
import csv
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import gi

gi.require_version("Gst", "1.0")
from gi.repository import Gst  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "common"))
from taptr_testing import Checks, fresh_dir, skip  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.environ.get("TAPTR_TEST_DATA", os.path.join(ROOT, "tests", "data"))
MODEL = os.path.join(DATA, "official-v1", "tiny-r18.weights.safetensors")
HEADER = ["frame", "pts_ns", "id", "x", "y", "visible", "visibility", "segment", "stream_time_ns"]
WIDTH, HEIGHT, RATE = 96, 64, 15
TEST_STREAM = ["videotestsrc", "is-live=true", "pattern=ball", "!",
               f"video/x-raw,width={WIDTH},height={HEIGHT},framerate={RATE}/1", "!",
               "x264enc", "tune=zerolatency", "speed-preset=ultrafast", "key-int-max=15", "!",
               "rtph264pay", "name=pay0", "pt=96", "config-interval=-1"]

CHECKS = Checks(file=sys.stderr)
fail = CHECKS.fail
groups = []  # the process groups started (servers, clients, scripts), killed on a SIGTERM


def step(message):
    print(f"=== {message}", file=sys.stderr, flush=True)


def skip_unless_available():
    try:
        gi.require_version("GstRtspServer", "1.0")
        from gi.repository import GstRtspServer  # noqa: F401
    except (ValueError, ImportError) as e:
        skip(f"no GstRtspServer-1.0 typelib ({e}); setup.sh installs gir1.2-gst-rtsp-server-1.0")
    missing = [name for name in ("videotestsrc", "x264enc", "rtph264pay", "rtspsrc", "rtph264depay", "avdec_h264",
                                 "matroskamux", "matroskademux", "mp4mux", "identity")
               if Gst.ElementFactory.find(name) is None]
    if missing:
        skip(f"GStreamer elements missing: {' '.join(missing)} (setup.sh installs their packages)")
    # The plugin under test is part of the build: its absence is a failure, not a skip.
    if Gst.ElementFactory.find("taptr") is None or Gst.ElementFactory.find("taptroverlay") is None:
        sys.exit("FAIL: GStreamer does not find taptr/taptroverlay (GST_PLUGIN_PATH: "
                 f"{os.environ.get('GST_PLUGIN_PATH_1_0', os.environ.get('GST_PLUGIN_PATH', ''))})")


def tracking_env(**settings):
    env = dict(os.environ)
    for name in ("POINTS", "GRID", "GRID_REGION", "QUERY_FILE", "TRACKS", "TAPTR_EXTRA", "OVERLAY_EXTRA", "OUTPUT",
                 "FRAMES", "RECONNECT", "DROP", "TRANSPORT", "LATENCY", "SOURCE", "PORT", "ADDRESS", "MOUNT"):
        env.pop(name, None)
    env.update(MODEL=MODEL, DEVICE="cpu", THREADS="1", INPUT_SIZE="64")
    env.update({k: str(v) for k, v in settings.items()})
    return env


class Server:
    """A process in a group of its own that prints its URL as the first line of its stdout."""

    def __init__(self, name, argv, env, log_dir):
        self.name = name
        self.log_path = os.path.join(log_dir, f"{name}.log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self.log, env=env, cwd=log_dir,
                                     start_new_session=True)
        groups.append(self.proc.pid)
        self.url = None
        self.stdout_rest = ""

    def wait_for_url(self, timeout=60):
        deadline = time.monotonic() + timeout
        line = b""
        while not line.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.proc.stdout], [], [], left)[0]:
                raise RuntimeError(f"{self.name} printed no URL within {timeout} s; log {self.log_path}")
            chunk = os.read(self.proc.stdout.fileno(), 1)
            if not chunk:
                raise RuntimeError(f"{self.name} exited ({self.proc.wait()}) without a URL: {self.tail()}")
            line += chunk
        self.url = line.decode().strip()
        if not self.url.startswith("rtsp://127.0.0.1:"):
            raise RuntimeError(f"{self.name} printed \"{self.url}\", not an rtsp://127.0.0.1:PORT/... URL")
        return self.url

    def port(self):
        return int(self.url.split(":")[2].split("/")[0])

    def alive(self):
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, grace=25):
        """Stops the whole group: sig, then SIGKILL after grace seconds. Returns the exit status."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                fail(f"{self.name} still running {grace} s after signal {sig}: killed")
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)  # whatever is left of the group
        except ProcessLookupError:
            pass
        status = self.proc.wait()
        self.stdout_rest = self.proc.stdout.read().decode()
        self.proc.stdout.close()
        self.log.close()
        return status

    def tail(self, lines=15):
        if not self.log.closed:
            self.log.flush()
        with open(self.log_path) as f:
            return "".join(f.readlines()[-lines:])


servers = []


def start_server(*args, **kwargs):
    server = Server(*args, **kwargs)
    servers.append(server)
    return server


def read_tracks(path):
    """{frame: {id: (pts_ns, x, y, visible, visibility)}} of a tracks CSV, checked line by line."""
    frames = {}
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0] != HEADER:
        raise AssertionError(f"{path}: header {rows[0] if rows else 'missing'}")
    for n, row in enumerate(rows[1:], 2):
        if len(row) != len(HEADER):
            raise AssertionError(f"{path}:{n}: {len(row)} fields")
        frame, pts, pid, x, y, visible, visibility, segment, _stream_time = row
        if segment != "0":
            raise AssertionError(f"{path}:{n}: segment {segment} in a stream without a flush")
        x, y, visibility = float(x), float(y), float(visibility)
        if not (math.isfinite(x) and math.isfinite(y) and 0 <= visibility <= 1 and visible in ("0", "1")):
            raise AssertionError(f"{path}:{n}: bad values {row}")
        points = frames.setdefault(int(frame), {})
        if int(pid) in points:
            raise AssertionError(f"{path}:{n}: point {pid} twice on frame {frame}")
        points[int(pid)] = (int(pts), x, y, visible == "1", visibility)
    return frames


def check_every_frame(path, frames, expected_frames, n_points, dropped=False):
    """Frames 0 ... expected_frames-1 (any number when None), each with points 0 ... n_points-1,
    PTS rising by about a frame duration (by one or more when frames may be dropped before taptr)."""
    if expected_frames is not None and sorted(frames) != list(range(expected_frames)):
        fail(f"{path}: frames {sorted(frames)[:5]}...{sorted(frames)[-3:]} ({len(frames)}), "
             f"expected 0-{expected_frames - 1}")
        return False
    if not frames or sorted(frames) != list(range(len(frames))):
        fail(f"{path}: frames not 0, 1, ... in order: {sorted(frames)[:10]}")
        return False
    ok = True
    for frame, points in sorted(frames.items()):
        if sorted(points) != list(range(n_points)):
            fail(f"{path}: frame {frame} has points {sorted(points)}, expected 0-{n_points - 1}")
            ok = False
            break
        if len({p[0] for p in points.values()}) != 1:
            fail(f"{path}: frame {frame}: points with different PTS")
            ok = False
    pts = [frames[f][0][0] for f in sorted(frames)]
    steps = [b - a for a, b in zip(pts, pts[1:])]
    duration = 1e9 / RATE
    # Live RTP timestamps: one frame apart, give or take network and scheduling jitter.
    if steps and not all(0.3 * duration < s < (600 if dropped else 3) * duration for s in steps):
        fail(f"{path}: PTS steps {min(steps)}-{max(steps)} ns, expected about {duration:.0f}"
             f"{' or a few times that' if dropped else ''}")
        ok = False
    return ok


def count_frames(path, demuxer):
    out = subprocess.run(["gst-launch-1.0", "filesrc", f"location={path}", "!", demuxer, "!", "fakesink",
                          "silent=false", "-v"], capture_output=True, text=True, timeout=120).stdout
    return sum(1 for line in out.splitlines() if "chain" in line)


def run_script(argv, env, cwd, timeout):
    """Runs a pipeline script in a group of its own (killed on a timeout); (status, stdout, stderr)."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=cwd,
                            text=True, start_new_session=True)
    groups.append(proc.pid)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        fail(f"{os.path.basename(argv[0])} still running after {timeout} s: killed")
    return proc.returncode, out, err


def wait_until(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.2)
    fail(f"{what}: not within {timeout} s")
    return False


def csv_frames(path):
    """Complete frames written so far (rows are flushed per decoded window)."""
    try:
        with open(path) as f:
            return max(sum(1 for _ in f) - 1, 0)
    except FileNotFoundError:
        return 0


def case_track(work):
    grid, frames = 3, 24
    step("rtsp-server.py: a live test stream on a free port of 127.0.0.1")
    server = start_server("server", ["/usr/bin/python3", os.path.join(ROOT, "pipelines", "rtsp-server.py"),
                                     "--port", "0", "--mount", "/camera", "--"] + TEST_STREAM,
                          dict(os.environ), work)
    url = server.wait_for_url()
    print(f"serving {url}", file=sys.stderr)

    step(f"rtsp-track.sh: FRAMES={frames} of it, tracks CSV and annotated Matroska file")
    status, out, err = run_script([os.path.join(ROOT, "pipelines", "rtsp-track.sh"), url, "tracked.mkv"],
                                  tracking_env(GRID=grid, FRAMES=frames, DROP=0, TRACKS="track.csv"), work, 120)
    with open(os.path.join(work, "track.log"), "w") as f:
        f.write(err)
    if status != 0:
        fail(f"rtsp-track.sh exited {status}: {err[-1500:]}")
    if out.split("\n") != ["wrote tracked.mkv", "wrote track.csv", ""]:
        fail(f"rtsp-track.sh printed {out!r}")
    if os.path.exists(os.path.join(work, "track.csv")):
        check_every_frame("track.csv", read_tracks(os.path.join(work, "track.csv")), frames, grid * grid)
    else:
        fail("no track.csv")
    n = count_frames(os.path.join(work, "tracked.mkv"), "matroskademux")
    if n != frames:
        fail(f"tracked.mkv has {n} frames, expected {frames}")
    if not server.alive():
        fail(f"the server died: {server.tail()}")

    step("rtsp-track.sh RECONNECT=1 TRANSPORT=tcp through a kill and a restart of the server")
    port = server.port()
    client = start_server("reconnecting client", [os.path.join(ROOT, "pipelines", "rtsp-track.sh"), url],
                          tracking_env(GRID=2, DROP=0, TRACKS="re.csv", RECONNECT=1, TRANSPORT="tcp"), work)
    wait_until(lambda: csv_frames(os.path.join(work, "re.csv")) >= 4 * 8, 60, "re.csv: 8 frames tracked")
    server.stop(signal.SIGKILL)  # gone at once, as a crash or a power cut
    # The client sees the end, and tries again in vain at least once.
    wait_until(lambda: client.tail(100).count("opening it again") >= 2, 60, "the client: a try without a server")
    step(f"the server again, on the same port {port}")
    server = start_server("server again", ["/usr/bin/python3", os.path.join(ROOT, "pipelines", "rtsp-server.py"),
                                           "--port", str(port), "--mount", "/camera", "--"] + TEST_STREAM,
                          dict(os.environ), work)
    if server.wait_for_url() != url:
        fail(f"the restarted server serves {server.url}, not {url}")
    wait_until(lambda: csv_frames(os.path.join(work, "re-2.csv")) >= 4 * 8, 60, "re-2.csv: 8 frames tracked")
    if not client.alive():
        fail(f"the reconnecting client exited: {client.tail()}")
    status = client.stop(signal.SIGINT)  # Ctrl-C: the end of the stream, files finished
    if status != 0:
        fail(f"the reconnecting client exited {status} on Ctrl-C: {client.tail()}")
    if client.stdout_rest.split("\n") != ["wrote re.csv", "wrote re-2.csv", ""]:
        fail(f"the reconnecting client printed {client.stdout_rest!r}")
    for name in ("re.csv", "re-2.csv"):
        path = os.path.join(work, name)
        if os.path.exists(path):
            check_every_frame(name, read_tracks(path), None, 4)
        else:
            fail(f"no {name}")
    if os.path.exists(os.path.join(work, "re-3.csv")):
        fail("re-3.csv: the tries that found no server left a file")
    print(f"re.csv: {len(read_tracks(os.path.join(work, 're.csv')))} frames, re-2.csv: "
          f"{len(read_tracks(os.path.join(work, 're-2.csv')))} frames", file=sys.stderr)


def coloured(pixel):
    r, g, b = pixel
    return max(r, g, b) > 100 and max(r, g, b) - min(r, g, b) > 60


def receive(url, work, name, limit, timeout):
    """Opens an RTSP stream with rtspsrc (over TCP: nothing lost) in gst-launch-1.0, its frames decoded
    to RGB into NAME.rgb, until the stream's end or `limit` frames. A client still running 8 s after
    its last frame (the server's end of stream, an RTCP BYE, comes at an RTCP interval, or not at all
    when the server's RTCP has stopped) gets Ctrl-C (an EOS), and 10 s later SIGKILL. Returns (frames, error); frames are
    (width, height, stride, bytes)."""
    path = os.path.join(work, f"{name}.rgb")
    frame_bytes = WIDTH * HEIGHT * 3  # rows of 288 bytes: no padding
    argv = ["gst-launch-1.0", "-e", "rtspsrc", f"location={url}", "protocols=tcp", "latency=200", "!", "rtph264depay",
            "!", "avdec_h264", "!", "videoconvert", "!", f"video/x-raw,format=RGB,width={WIDTH},height={HEIGHT}", "!",
            "identity", f"eos-after={limit + 1}", "!", "filesink", f"location={path}"]
    log = open(os.path.join(work, f"{name}.log"), "w")
    proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    groups.append(proc.pid)
    started = time.monotonic()
    last_count, last_change = 0, started
    error = None
    interrupted = None
    try:
        while proc.poll() is None:
            time.sleep(0.1)
            now = time.monotonic()
            count = os.path.getsize(path) // frame_bytes if os.path.exists(path) else 0
            if count != last_count:
                last_count, last_change = count, now
            if interrupted is None and count > 0 and now - last_change > 8:
                print(f"{name}: no end of stream 8 s after frame {count}: Ctrl-C", file=sys.stderr)
                os.killpg(proc.pid, signal.SIGINT)
                interrupted = now
            elif interrupted is not None and now - interrupted > 10:
                print(f"WARNING: {name}: gst-launch-1.0 still running 10 s after Ctrl-C: killed", file=sys.stderr)
                os.killpg(proc.pid, signal.SIGKILL)
                break
            elif now - started > timeout:
                error = f"not done in {timeout} s ({count} frames)"
                os.killpg(proc.pid, signal.SIGKILL)
                break
        status = proc.wait()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
    if error is None and status != 0 and interrupted is None:
        with open(log.name) as f:
            error = f"gst-launch-1.0 exited {status}: {''.join(f.readlines()[-6:])}"
    data = open(path, "rb").read() if os.path.exists(path) else b""
    if len(data) % frame_bytes:
        error = error or f"{name}.rgb: {len(data)} bytes, not a whole number of frames"
    frames = [(WIDTH, HEIGHT, WIDTH * 3, data[i:i + frame_bytes]) for i in range(0, len(data) - frame_bytes + 1,
                                                                              frame_bytes)]
    return frames, error


def pixel(frame, x, y):
    w, h, stride, data = frame
    i = y * stride + x * 3
    return data[i], data[i + 1], data[i + 2]


def case_serve(work):
    n_frames, grid = 30, 2
    step(f"input: {n_frames} black frames of {WIDTH}x{HEIGHT}, H.264 in MP4")
    subprocess.run(["gst-launch-1.0", "-q", "videotestsrc", "pattern=black", f"num-buffers={n_frames}", "!",
                    f"video/x-raw,width={WIDTH},height={HEIGHT},framerate={RATE}/1", "!", "x264enc", "!", "mp4mux",
                    "!", "filesink", "location=black.mp4"], cwd=work, check=True, timeout=60)

    step("rtsp-serve.sh black.mp4 on a free port of 127.0.0.1")
    server = start_server("rtsp-serve.sh", [os.path.join(ROOT, "pipelines", "rtsp-serve.sh"), "black.mp4"],
                          tracking_env(PORT=0, MOUNT="/annotated", GRID=grid, TRACKS="served.csv",
                                       OVERLAY_EXTRA="trail-length=0"), work)
    url = server.wait_for_url()
    if not url.endswith("/annotated"):
        fail(f"rtsp-serve.sh serves {url}, not .../annotated")
    print(f"serving {url}", file=sys.stderr)

    step("a client: rtspsrc, every frame counted and looked at")
    frames, error = receive(url, work, "client", n_frames + 1, 90)  # one more: a frame too many is seen
    if error:
        fail(f"client: {error}")
    if len(frames) != n_frames:
        fail(f"the client got {len(frames)} frames, expected {n_frames}")
    status = server.stop(signal.SIGINT)
    if status != 0:
        fail(f"rtsp-serve.sh exited {status} on Ctrl-C: {server.tail()}")
    if server.stdout_rest.split("\n") != ["wrote served.csv", ""]:
        fail(f"rtsp-serve.sh printed {server.stdout_rest!r} after the URL")
    tracks = read_tracks(os.path.join(work, "served.csv"))
    check_every_frame("served.csv", tracks, n_frames, grid * grid)

    # The overlay: on a black input, the discs (or rings, for occluded points) of radius 4 are the
    # only colour (no trails: trail-length=0). Each point inside the frame has coloured pixels
    # within 5 px of its position; the black input, coded twice, has none farther than 8 px from
    # every point.
    drawn = missing = 0
    for i, frame in enumerate(frames[:n_frames]):
        w, h = frame[0], frame[1]
        if (w, h) != (WIDTH, HEIGHT):
            fail(f"frame {i} is {w}x{h}")
            break
        near = set()
        for pid, (pts, x, y, visible, visibility) in tracks.get(i, {}).items():
            near |= {(px, py) for py in range(round(y) - 8, round(y) + 9) for px in range(round(x) - 8, round(x) + 9)}
            if not (0 <= x < w and 0 <= y < h):
                continue
            found = any(coloured(pixel(frame, px, py))
                        for py in range(max(0, round(y) - 5), min(h, round(y) + 6))
                        for px in range(max(0, round(x) - 5), min(w, round(x) + 6)))
            drawn += found
            missing += not found
        stray = sum(1 for py in range(h) for px in range(w) if (px, py) not in near and coloured(pixel(frame, px, py)))
        if stray:
            fail(f"frame {i}: {stray} coloured pixels away from every tracked point")
            break
    if missing or not drawn:
        fail(f"{missing} points of served.csv without a drawn disc where they are ({drawn} with one)")
    print(f"client: {len(frames)} frames, {drawn} points drawn where served.csv has them", file=sys.stderr)

    step("rtsp-serve.sh of an RTSP input: a live test stream served by rtsp-server.py, tracked, served again")
    source = start_server("source server", ["/usr/bin/python3", os.path.join(ROOT, "pipelines", "rtsp-server.py"),
                                            "--port", "0", "--mount", "/camera", "--"] + TEST_STREAM,
                          dict(os.environ), work)
    source_url = source.wait_for_url()
    relay = start_server("rtsp-serve.sh relay", [os.path.join(ROOT, "pipelines", "rtsp-serve.sh"), source_url],
                         tracking_env(PORT=0, GRID=grid, TRACKS="relay.csv"), work)
    relay_url = relay.wait_for_url()
    if relay_url == source_url:
        fail(f"rtsp-serve.sh serves the URL of its input, {relay_url}")
    wanted = 20
    frames, error = receive(relay_url, work, "relay-client", wanted, 90)
    if error:
        fail(f"client of the relay: {error}")
    if len(frames) != wanted or any((f[0], f[1]) != (WIDTH, HEIGHT) for f in frames):
        fail(f"the client of the relay got {len(frames)} frames (sizes {sorted({(f[0], f[1]) for f in frames})}), "
             f"expected {wanted} of {WIDTH}x{HEIGHT}")
    status = relay.stop(signal.SIGINT)
    if status != 0:
        fail(f"rtsp-serve.sh (relay) exited {status} on Ctrl-C: {relay.tail()}")
    source.stop(signal.SIGINT)
    relay_tracks = read_tracks(os.path.join(work, "relay.csv"))
    # Live: the frames inference could not keep up with were dropped before taptr; those it got
    # have every point, the last ones too (the EOS on Ctrl-C drains the element).
    if check_every_frame("relay.csv", relay_tracks, None, grid * grid, dropped=True) and len(relay_tracks) < wanted:
        fail(f"relay.csv has {len(relay_tracks)} frames, fewer than the {wanted} the client got")
    print(f"relay: the client got {len(frames)} frames, relay.csv has {len(relay_tracks)}", file=sys.stderr)


def main():
    if len(sys.argv) != 2 or sys.argv[1] not in ("track", "serve"):
        sys.exit("usage: test-rtsp.py track|serve")
    case = sys.argv[1]
    Gst.init(None)
    skip_unless_available()
    work = os.path.join(os.environ.get("TAPTR_TEST_SCRATCH", "/tmp"), f"rtsp-{case}")
    fresh_dir(work)
    # meson stops a test that runs past its timeout with SIGTERM, and SIGKILL half a second later:
    # the servers' groups are killed at once then.
    def terminated(*_):
        for pid in groups:
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        print("FAIL: terminated (the servers and clients killed)", file=sys.stderr, flush=True)
        os._exit(1)
    signal.signal(signal.SIGTERM, terminated)
    started = time.monotonic()
    try:
        (case_track if case == "track" else case_serve)(work)
    except (RuntimeError, AssertionError, subprocess.SubprocessError, OSError) as e:
        fail(str(e))
    finally:
        for server in servers:
            if server.proc.returncode is None:
                server.stop(signal.SIGINT)
    for server in servers:
        try:
            os.killpg(server.proc.pid, 0)
            fail(f"{server.name}: its process group is still there")
        except ProcessLookupError:
            pass
    if CHECKS.failures:
        print(f"{len(CHECKS.failures)} failures; logs in {work}", file=sys.stderr)
        sys.exit(1)
    print(f"rtsp {case}: passed in {time.monotonic() - started:.1f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
