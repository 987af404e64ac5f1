"""Live and remote sources: an mp4 served over HTTP on 127.0.0.1, read as a stream."""

from __future__ import annotations

import functools
import http.server
import json
import threading

import av
import pytest

from test_cli import assert_one_line_error, run, run_here


def faststart_copy(src, dst):
    """The same packets with the index first, as a web server would offer a video."""
    with (
        av.open(str(src)) as i,
        av.open(str(dst), "w", format="mp4", options={"movflags": "faststart"}) as o,
    ):
        s = i.streams.video[0]
        out = o.add_stream_from_template(s)
        for p in i.demux(s):
            if p.dts is None:
                continue
            p.stream = out
            o.mux(p)
    return dst


@pytest.fixture(scope="module")
def server(tmp_path_factory, samples):
    root = tmp_path_factory.mktemp("www")
    faststart_copy(samples / "udacity_clip.mp4", root / "clip.mp4")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(root))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture()
def counted(tmp_path, samples):
    """A server that counts the GET requests it answers."""
    faststart_copy(samples / "udacity_clip.mp4", tmp_path / "clip.mp4")
    gets = []

    class Counting(http.server.SimpleHTTPRequestHandler):
        def do_GET(self):
            gets.append(self.path)
            super().do_GET()

        def log_message(self, *args):
            pass

    handler = functools.partial(Counting, directory=str(tmp_path))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/clip.mp4", gets
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture()
def dropping(tmp_path, samples):
    """A server that sends the first 40 % of an MPEG-TS copy of the clip, then hangs up."""
    src = tmp_path / "clip.ts"
    with (
        av.open(str(samples / "udacity_clip.mp4")) as i,
        av.open(str(src), "w", format="mpegts") as o,
    ):
        s = i.streams.video[0]
        out = o.add_stream_from_template(s)
        for p in i.demux(s):
            if p.dts is not None:
                p.stream = out
                o.mux(p)
    data = src.read_bytes()

    class Dropping(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data[: int(0.4 * len(data))])
            self.close_connection = True

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Dropping)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/clip.ts"
    httpd.shutdown()
    httpd.server_close()


def test_a_stream_that_drops_during_the_set_up_keeps_the_frames_it_sent(dropping, tmp_path):
    # the set-up reads the first 72 frames; this stream breaks off before them
    out = tmp_path / "o"
    res = run("detect", dropping, "-o", str(out), "--no-video")
    assert res.returncode == 2, res.stderr
    assert "camera auto: vanishing point" in res.stderr
    records = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    assert 5 < len(records) < 60
    assert [r["frame"] for r in records] == list(range(len(records)))
    assert (out / "camera.json").is_file()
    assert not list(out.glob("*.part"))


def test_an_mp4_indexed_at_its_end_from_a_server_that_cannot_seek_is_explained(samples, tmp_path):
    # python's http.server answers no range requests, and the sample's index is at its end
    root = tmp_path / "www"
    root.mkdir()
    (root / "clip.mp4").write_bytes((samples / "udacity_clip.mp4").read_bytes())
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(root))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{httpd.server_address[1]}/clip.mp4"
        res = run("detect", url, "-o", str(tmp_path / "o"), "--no-video")
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert_one_line_error(res)
    assert "+faststart" in res.stderr


def test_a_stream_is_opened_once_and_its_setup_frames_are_run(counted, tmp_path):
    """Set up on the first seconds, then run them and go on, on one connection (it was
    three: the set-up, the frame rate, the run). Some cameras take one client at a time."""
    from clearlane.io.sources import VideoReader

    url, gets = counted
    reader = VideoReader(url)
    assert len(list(reader)) == 60
    one_read = len(gets)
    gets.clear()
    out = tmp_path / "o"
    res = run("detect", url, "-o", str(out), "--no-video")
    assert res.returncode == 0, res.stderr
    assert "camera auto: vanishing point" in res.stderr
    assert len(gets) == one_read, gets
    records = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(60))  # the set-up's frames too


def test_detect_reads_an_http_url_as_a_stream_and_sets_the_view_up(server, tmp_path):
    out = tmp_path / "o"
    res = run("detect", f"{server}/clip.mp4", "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "camera auto: vanishing point" in res.stderr
    records = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(60))
    assert sum(r["found"] for r in records) >= 57
    assert records[0]["name"] == "127.0.0.1_clip_000000"
    with av.open(str(out / "annotated.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == 60
    assert (out / "camera.json").is_file()


def test_the_default_output_folder_of_a_url_is_named_after_it(server, tmp_path):
    # with credentials in the URL: the password is in no message and no file
    url = server.replace("http://", "http://viewer:s3cret@") + "/clip.mp4"
    res = run("detect", url, "--no-video", "--camera", "udacity", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "clearlane-out" / "127.0.0.1_clip"
    assert (out / "lanes.jsonl").is_file()
    summary = (out / "summary.json").read_text()
    assert "viewer:***@127.0.0.1" in summary
    assert "s3cret" not in summary + res.stderr + res.stdout


def test_a_file_url_is_the_local_file_it_names(tmp_path, samples):
    from clearlane.errors import ClearlaneError
    from clearlane.io.sources import file_url_path

    # as a file manager copies it: a space quoted as %20
    clip = tmp_path / "my clips" / "a.mp4"
    clip.parent.mkdir()
    clip.write_bytes((samples / "udacity_clip.mp4").read_bytes())
    url = "file://" + str(clip).replace(" ", "%20")
    assert file_url_path(url) == str(clip) and file_url_path("file://localhost/x") == "/x"
    assert file_url_path("file:/x/a.mp4") == "/x/a.mp4"  # RFC 8089's short form
    with pytest.raises(ClearlaneError, match="quote"):
        file_url_path("file:///tmp/what?.mp4")  # a ? must be %3F: not cut off silently
    res = run("detect", url, "-o", str(tmp_path / "o"), "--no-video", "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "o" / "lanes.jsonl").is_file()
    res = run_here("detect", "file://far/x.mp4", "-o", str(tmp_path / "p"))
    assert_one_line_error(res, "a file on another host (far)")


def test_a_url_that_is_not_there_is_a_one_line_error(server, tmp_path):
    out = tmp_path / "o"
    url = server.replace("http://", "http://viewer:s3cret@") + "/missing.mp4"
    res = run_here("detect", url, "-o", str(out))
    assert_one_line_error(res, "viewer:***@", "missing.mp4", "cannot open the stream")
    assert "s3cret" not in res.stderr
    assert not out.exists()


def test_an_open_reader_refused_before_it_is_read_is_closed(tmp_path, samples):
    from clearlane.errors import ClearlaneError
    from clearlane.io.sources import VideoReader
    from clearlane.runner import run_to_outputs

    reader = VideoReader(samples / "udacity_clip.mp4")
    closed = []
    reader.close = lambda: closed.append(True)
    (tmp_path / "j").mkdir()  # --jsonl at a folder: refused before any frame is read
    with pytest.raises(ClearlaneError):
        run_to_outputs(
            samples / "udacity_clip.mp4", tmp_path / "o", reader=reader, jsonl=tmp_path / "j"
        )
    assert closed == [True] and not reader.iterated
