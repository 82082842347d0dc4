#!/usr/bin/python3
"""Serves a GStreamer pipeline as an RTSP stream (gst-rtsp-server, through its GObject
introspection binding: Debian's gir1.2-gst-rtsp-server-1.0 and python3-gi).

    rtsp-server.py [--address ADDR] [--port PORT] [--mount PATH] ELEMENT [! ELEMENT ...]

The pipeline is given in gst-launch-1.0's syntax, one word per argument, and must end in RTP
payloaders named pay0, pay1, ... (e.g. "... ! x264enc ! rtph264pay name=pay0 pt=96").
PORT 0 takes a free port. Once the server listens, the URL to open is printed on stdout (one
line, "rtsp://ADDR:PORT/PATH"), so a caller may read it; everything else goes to stderr.

The pipeline is shared: all clients see the same one, started when the first client asks for the
stream and stopped (with an EOS first, so that files it writes are finished; without it if it has
not gone through in 10 s) when the last one leaves; the next client starts it again from the
beginning. A file source plays once (its EOS
ends the stream, clients get an RTCP BYE); a live source plays as long as clients watch.
SIGINT or SIGTERM stops the server, its pipeline too.
"""
import argparse
import signal
import sys
import time

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GLib", "2.0")
from gi.repository import GLib, Gst  # noqa: E402

try:
    gi.require_version("GstRtspServer", "1.0")
    from gi.repository import GstRtspServer  # noqa: E402
except (ValueError, ImportError):
    sys.exit("rtsp-server.py: the GstRtspServer-1.0 typelib is missing "
             "(Debian: apt-get install gir1.2-gst-rtsp-server-1.0, or run setup.sh)")


def log(message):
    print(f"rtsp-server: {message}", file=sys.stderr, flush=True)


def parse(words):
    """The pipeline as a bin, as gst-rtsp-server wants it; a GLib.Error on a bad description."""
    return Gst.parse_launchv_full(words, None, Gst.ParseFlags.PLACE_IN_BIN | Gst.ParseFlags.FATAL_ERRORS)


class Factory(GstRtspServer.RTSPMediaFactory):
    def __init__(self, words):
        super().__init__()
        self.words = words

    def do_create_element(self, url):
        try:
            return parse(self.words)
        except GLib.Error as e:
            log(f"cannot make the pipeline: {e.message}")
            return None


def on_bus_message(bus, message, pipeline):
    if message.type == Gst.MessageType.ERROR:
        err, debug = message.parse_error()
        log(f"pipeline error from {message.src.get_name()}: {err.message} ({debug})")
    elif message.type == Gst.MessageType.WARNING:
        err, debug = message.parse_warning()
        log(f"pipeline warning from {message.src.get_name()}: {err.message}")
    elif message.type == Gst.MessageType.EOS and message.src == pipeline:
        log("end of stream")


# The pipelines running now (one per shared media), so that a stop can wait for them.
running = set()
stopping = None


def on_media_configure(factory, media):
    # The media watches the pipeline's bus itself; sync messages let us see its errors as well.
    pipeline = media.get_element().get_parent()
    bus = pipeline.get_bus() if pipeline is not None else None
    if bus is not None:
        bus.enable_sync_message_emission()
        bus.connect("sync-message", on_bus_message, pipeline)
    log("pipeline started")
    running.add(media)
    media.connect("unprepared", on_media_unprepared)


def on_media_unprepared(media):
    running.discard(media)
    unpreparing.pop(media, None)
    log("pipeline stopped")
    if not running and stopping is not None:
        stopping.quit()


# A pipeline stops with an EOS first (set_eos_shutdown) and is done once the EOS has reached its
# sinks; under load that EOS has been seen not to arrive, leaving the stream "unpreparing" and every
# new client refused (503). Past UNPREPARE_WAIT_S, the end is declared on the pipeline's bus, which
# finishes the stop without it (the frames still held by taptr are then lost).
UNPREPARE_WAIT_S = 10
unpreparing = {}


def watch_unprepare():
    now = time.monotonic()
    for media in list(running):
        if media.get_status() != GstRtspServer.RTSPMediaStatus.UNPREPARING:
            unpreparing.pop(media, None)
            continue
        since = unpreparing.setdefault(media, now)
        if since is not None and now - since > UNPREPARE_WAIT_S:
            log(f"the end of stream has not gone through the pipeline in {UNPREPARE_WAIT_S} s: stopping it without")
            pipeline = media.get_element().get_parent()
            if pipeline is not None:
                pipeline.get_bus().post(Gst.Message.new_eos(pipeline))
            unpreparing[media] = None  # once
    return True


def on_client_connected(server, client):
    connection = client.get_connection()
    ip = connection.get_ip() if connection is not None else "?"
    log(f"client connected from {ip}")
    client.connect("closed", lambda c: log(f"client {ip} left"))


def main():
    parser = argparse.ArgumentParser(description="Serves a GStreamer pipeline over RTSP.",
                                     usage="%(prog)s [--address ADDR] [--port PORT] [--mount PATH] "
                                           "ELEMENT [! ELEMENT ...]")
    parser.add_argument("--address", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1; 0.0.0.0: all interfaces)")
    parser.add_argument("--port", type=int, default=8554, help="TCP port (default 8554; 0: a free one)")
    parser.add_argument("--mount", default="/taptr", help="path of the stream (default /taptr)")
    parser.add_argument("pipeline", nargs=argparse.REMAINDER,
                        help="the pipeline, gst-launch-1.0 syntax, ending in payloaders pay0, pay1, ...")
    args = parser.parse_args()
    if args.pipeline and args.pipeline[0] == "--":
        args.pipeline = args.pipeline[1:]
    if not args.pipeline:
        parser.error("no pipeline given")
    if not 0 <= args.port <= 65535:
        parser.error(f"port {args.port} is not in 0-65535")
    mount = args.mount if args.mount.startswith("/") else "/" + args.mount

    Gst.init(None)
    # A bad description fails here, at once, rather than when a client comes.
    try:
        probe = parse(args.pipeline)
    except GLib.Error as e:
        sys.exit(f"rtsp-server.py: bad pipeline: {e.message}")
    if probe.get_by_name("pay0") is None:
        sys.exit("rtsp-server.py: the pipeline has no payloader named pay0 "
                 "(end it with e.g. \"rtph264pay name=pay0 pt=96\")")
    del probe

    server = GstRtspServer.RTSPServer()
    server.set_address(args.address)
    server.set_service(str(args.port))
    factory = Factory(args.pipeline)
    factory.set_shared(True)
    factory.set_eos_shutdown(True)
    factory.connect("media-configure", on_media_configure)
    server.get_mount_points().add_factory(mount, factory)
    server.connect("client-connected", on_client_connected)
    if server.attach(None) == 0:
        sys.exit(f"rtsp-server.py: cannot listen on {args.address}:{args.port} (in use, or not an address of "
                 f"this machine)")
    port = server.get_bound_port()
    host = "127.0.0.1" if args.address in ("0.0.0.0", "") else args.address
    if ":" in host:
        host = f"[{host}]"
    print(f"rtsp://{host}:{port}{mount}", flush=True)
    if args.address in ("0.0.0.0", "::"):
        log(f"listening on all interfaces, port {port}: from another machine open rtsp://THIS-HOST:{port}{mount}")

    GLib.timeout_add(500, watch_unprepare)
    loop = GLib.MainLoop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        GLib.unix_signal_add(GLib.PRIORITY_DEFAULT, sig, lambda: (loop.quit(), False)[1])
    loop.run()
    log("stopping")
    # Ends the clients and sessions, so the pipelines stop: an EOS first, so that their elements
    # finish their files (up to UNPREPARE_WAIT_S + 5 s: the watch above ends a stuck stop first).
    global stopping
    stopping = GLib.MainLoop()
    server.client_filter(lambda srv, client, data: GstRtspServer.RTSPFilterResult.REMOVE, None)
    server.get_session_pool().filter(lambda pool, session, data: GstRtspServer.RTSPFilterResult.REMOVE, None)
    if running:
        GLib.timeout_add_seconds(UNPREPARE_WAIT_S + 5, lambda: (stopping.quit(), False)[1])
        stopping.run()


if __name__ == "__main__":
    main()
