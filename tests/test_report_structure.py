"""``report.html`` and ``replay.html`` of a real run, parsed with the standard library (no browser needed).

What any report must hold, whatever its layout (the browser test, ``test_browser.py``, checks rendering):

- self-contained: nothing is loaded from the network (no ``http(s)://`` or ``//`` in a ``src``, in a
  ``<link href>``, in CSS ``url()`` or ``@import``, or fetched/imported by a script), and no local file is
  needed either (images are ``data:`` URIs; relative links only point at files of the same run);
- a title naming the trial;
- the figures embedded: at least as many embedded figures (``<img src="data:...">`` that decode, inline
  ``<svg>``, ``<canvas>``) as the run wrote PNG figures;
- the summary: a "Summary" heading and ``summary.json``'s content embedded as JSON equal to the file;
- a relative link to ``replay.html`` when the run wrote one.

What any replay must hold: self-contained, every Meshcat command in it decodes (msgpack in base64
``data:`` URIs), one animation whose tracks all have the same frames, one animated skeleton node per
massive body of the model, GRF arrows per foot for each GRF source the run had.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import re
import struct
from html.parser import HTMLParser
from pathlib import Path

import pytest

# ------------------------------------------------------------------------------------------- parsing


class Page(HTMLParser):
    """Tags with attributes, visible text, script and style contents, title and headings of one HTML page."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self.scripts: list[tuple[dict, str]] = []
        self.styles: list[str] = []
        self.title = ""
        self.headings: list[str] = []
        self.pre: list[str] = []
        self._stack: list[tuple[str, dict, list[str]]] = []
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = {k: (v or "") for k, v in attrs}
        self.tags.append((tag, a))
        if tag in ("script", "style", "title", "pre", "h1", "h2", "h3", "h4"):
            self._stack.append((tag, a, []))

    def handle_startendtag(self, tag, attrs):
        self.tags.append((tag, {k: (v or "") for k, v in attrs}))

    def handle_endtag(self, tag):
        if self._stack and self._stack[-1][0] == tag:
            _, a, buf = self._stack.pop()
            s = "".join(buf)
            if tag == "script":
                self.scripts.append((a, s))
            elif tag == "style":
                self.styles.append(s)
            elif tag == "title":
                self.title = s.strip()
            elif tag == "pre":
                self.pre.append(s)
            else:
                self.headings.append(s.strip())
            if self._stack and tag not in ("script", "style"):
                self._stack[-1][2].append(s)

    def handle_data(self, data):
        if self._stack:
            self._stack[-1][2].append(data)
        if not self._stack or self._stack[-1][0] not in ("script", "style"):
            self.text.append(data)

    def attrs(self, name: str):
        """Every (tag, value) of attribute ``name``."""
        return [(t, a[name]) for t, a in self.tags if name in a]


_REMOTE = re.compile(r"^\s*(?:https?:)?//", re.I)
_CSS_REMOTE = re.compile(r"(?:url\(\s*[\"']?\s*(?:https?:)?//|@import\s+[\"']?\s*(?:url\()?\s*[\"']?(?:https?:)?//)", re.I)
_JS_REMOTE = re.compile(r"(?:\bfetch|\bimport|importScripts|\bopen)\s*\(\s*[\"'`](?:https?:)?//|\bfrom\s+[\"'](?:https?:)?//", re.I)


def assert_self_contained(page: Page, folder: Path, name: str):
    """Nothing from the network; relative references only to files that exist in ``folder``."""
    for tag, v in page.attrs("src"):
        assert not _REMOTE.match(v), f"{name}: <{tag} src={v[:80]!r}> loads from the network"
        assert v.startswith(("data:", "blob:")) or v == "", f"{name}: <{tag} src={v[:80]!r}> needs a file next to the page"
    for tag, v in page.attrs("href"):
        if tag in ("link", "base"):
            assert not _REMOTE.match(v), f"{name}: <{tag} href={v[:80]!r}> loads from the network"
        if tag == "link" and not v.startswith("data:"):
            pytest.fail(f"{name}: <link href={v[:80]!r}> needs a file next to the page")
        if tag == "a" and v and not _REMOTE.match(v) and not v.startswith(("#", "data:", "mailto:", "javascript:")):
            assert (folder / v.split("#")[0]).is_file(), f"{name}: link to {v!r}, which the run did not write"
    css = page.styles + [a["style"] for _, a in page.tags if "style" in a]
    for s in css:
        assert not _CSS_REMOTE.search(s), f"{name}: CSS loads from the network: {_CSS_REMOTE.search(s).group(0)!r}"
    for _, s in page.scripts:
        m = _JS_REMOTE.search(s)
        assert m is None, f"{name}: a script fetches from the network: {s[max(0, m.start() - 40):m.end() + 40]!r}"


def embedded_figures(page: Page) -> int:
    """Number of figures embedded in the page; every ``data:image`` source must decode to an image."""
    n = 0
    magic = {"png": b"\x89PNG\r\n\x1a\n", "jpeg": b"\xff\xd8\xff", "gif": b"GIF8", "webp": b"RIFF"}
    for tag, v in page.attrs("src"):
        if tag != "img":
            continue
        m = re.match(r"data:image/([a-z+]+)(;base64)?,(.*)$", v, re.S)
        assert m, f"<img src={v[:60]!r}> is not an embedded image"
        kind, b64, payload = m.groups()
        if kind == "svg+xml":
            assert "<svg" in (base64.b64decode(payload).decode() if b64 else payload)
        else:
            assert b64, f"<img> {kind} data not base64"
            try:
                raw = base64.b64decode(payload, validate=True)
            except binascii.Error as e:
                pytest.fail(f"<img> {kind} data does not decode: {e}")
            assert raw.startswith(magic.get(kind, b"")) and len(raw) > 100, f"<img> data is not a {kind} image"
        n += 1
    n += sum(1 for t, _ in page.tags if t in ("svg", "canvas"))
    return n


def msgpack_unpack(b: bytes):
    """Decode one MessagePack value (the subset Meshcat writes; ext types as ("ext", code, bytes))."""

    def dec(i):
        t = b[i]
        i += 1
        if t <= 0x7F:
            return t, i
        if t >= 0xE0:
            return t - 0x100, i
        if 0x80 <= t <= 0x8F:
            return mapping(i, t & 0x0F)
        if 0x90 <= t <= 0x9F:
            return array(i, t & 0x0F)
        if 0xA0 <= t <= 0xBF:
            n = t & 0x1F
            return b[i:i + n].decode(), i + n
        if t in (0xC0, 0xC2, 0xC3):
            return {0xC0: None, 0xC2: False, 0xC3: True}[t], i
        if t in (0xC4, 0xC5, 0xC6, 0xD9, 0xDA, 0xDB):  # bin 8/16/32, str 8/16/32
            w = {0xC4: 1, 0xC5: 2, 0xC6: 4, 0xD9: 1, 0xDA: 2, 0xDB: 4}[t]
            n = int.from_bytes(b[i:i + w], "big")
            i += w
            return (bytes(b[i:i + n]) if t < 0xD9 else b[i:i + n].decode()), i + n
        if t in (0xC7, 0xC8, 0xC9):  # ext 8/16/32
            w = {0xC7: 1, 0xC8: 2, 0xC9: 4}[t]
            n = int.from_bytes(b[i:i + w], "big")
            return ("ext", b[i + w], bytes(b[i + w + 1:i + w + 1 + n])), i + w + 1 + n
        if t in (0xD4, 0xD5, 0xD6, 0xD7, 0xD8):  # fixext 1..16
            n = 1 << (t - 0xD4)
            return ("ext", b[i], bytes(b[i + 1:i + 1 + n])), i + 1 + n
        if t == 0xCA:
            return struct.unpack(">f", b[i:i + 4])[0], i + 4
        if t == 0xCB:
            return struct.unpack(">d", b[i:i + 8])[0], i + 8
        if 0xCC <= t <= 0xCF:
            w = 1 << (t - 0xCC)
            return int.from_bytes(b[i:i + w], "big"), i + w
        if 0xD0 <= t <= 0xD3:
            w = 1 << (t - 0xD0)
            return int.from_bytes(b[i:i + w], "big", signed=True), i + w
        if t in (0xDC, 0xDD):
            w = 2 if t == 0xDC else 4
            return array(i + w, int.from_bytes(b[i:i + w], "big"))
        if t in (0xDE, 0xDF):
            w = 2 if t == 0xDE else 4
            return mapping(i + w, int.from_bytes(b[i:i + w], "big"))
        raise ValueError(f"not MessagePack: type byte {t:#x} at {i - 1}")

    def array(i, n):
        out = []
        for _ in range(n):
            v, i = dec(i)
            out.append(v)
        return out, i

    def mapping(i, n):
        out = {}
        for _ in range(n):
            k, i = dec(i)
            out[k], i = dec(i)
        return out, i

    v, end = dec(0)
    assert end == len(b), f"{len(b) - end} bytes after the MessagePack value"
    return v


def meshcat_commands(text: str) -> list[dict]:
    """The Meshcat commands a static Meshcat page replays (base64 MessagePack data: URIs)."""
    chunks = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", text)
    return [msgpack_unpack(base64.b64decode(c, validate=True)) for c in chunks]


# --------------------------------------------------------------------------------------------- tests


def test_page_parser_and_checks_catch_what_they_must(tmp_path):
    """The checks themselves: a remote script, a file reference, a broken image and a bad payload all fail."""
    ok = Page("<html><head><title>t</title><style>body{color:red}</style></head><body><h2>Summary</h2>"
              "<img src='data:image/svg+xml;base64," + base64.b64encode(b"<svg></svg>").decode() + "'><pre>{}</pre></body></html>")
    assert_self_contained(ok, tmp_path, "ok")
    assert ok.title == "t" and ok.headings == ["Summary"] and ok.pre == ["{}"] and embedded_figures(ok) == 1
    for bad in ("<script src='https://cdn.example.org/x.js'></script>", "<link rel=stylesheet href='//cdn.example.org/x.css'>",
                "<img src='fig.png'>", "<style>@import url(https://fonts.example.org/a.css);</style>",
                "<script>fetch('https://example.org/data')</script>", "<a href='replay.html'>replay</a>"):
        with pytest.raises((AssertionError, pytest.fail.Exception)):
            assert_self_contained(Page(bad), tmp_path, "bad")
    (tmp_path / "replay.html").write_text("x")
    assert_self_contained(Page("<a href='replay.html'>replay</a><a href='https://doi.org/10.1/x'>paper</a>"), tmp_path, "links")
    with pytest.raises(AssertionError):
        embedded_figures(Page("<img src='data:image/png;base64," + base64.b64encode(b"not a png" * 20).decode() + "'>"))
    assert msgpack_unpack(bytes.fromhex("82a474797065a46b657973a178" "93cb3ff0000000000000c3c0")) == {"type": "keys", "x": [1.0, True, None]}
    with pytest.raises((ValueError, AssertionError, IndexError)):
        msgpack_unpack(b"\xc1")


@pytest.fixture(scope="module")
def report(demo_outputs):
    out = demo_outputs
    return out, Page((out / "report.html").read_text(encoding="utf-8")), json.loads((out / "summary.json").read_text())


def test_report_is_self_contained_titled_with_figures_and_summary(report):
    out, page, summary = report
    assert_self_contained(page, out, "report.html")
    # the title names the trial (its source)
    assert page.title, "report.html has no <title>"
    source = str(summary["source"])
    assert Path(source).name in page.title or source.split("(")[0] in page.title, (page.title, source)
    # every figure the run wrote is in the page, embedded
    pngs = sorted(out.glob("*.png"))
    assert embedded_figures(page) >= max(1, len(pngs)), f"{embedded_figures(page)} embedded figures for {len(pngs)} PNG files"
    # the summary: a heading, and summary.json's content embedded as JSON equal to the file
    assert any("summary" in h.lower() for h in page.headings), page.headings
    blobs = page.pre + [s for a, s in page.scripts if a.get("type", "").endswith("json")]
    parsed = []
    for b in blobs:
        try:
            parsed.append(json.loads(b))
        except ValueError:
            pass
    assert summary in parsed, "summary.json's content is not embedded in report.html"
    # and its headline numbers are in the visible text
    text = " ".join(page.text)
    assert str(summary["n_frames"]) in text


def test_report_links_to_the_replay(report):
    out, page, _ = report
    assert (out / "replay.html").is_file()
    assert any(t == "a" and v.split("#")[0] == "replay.html" for t, v in page.attrs("href")), "no <a href='replay.html'> in report.html"


@pytest.fixture(scope="module")
def replay(demo_outputs):
    out = demo_outputs
    text = (out / "replay.html").read_text(encoding="utf-8")
    cmds = meshcat_commands(text)
    anims = [c for c in cmds if c.get("type") == "set_animation"]
    assert len(anims) == 1, f"{len(anims)} animations in replay.html"
    tracks = {}
    for a in anims[0]["animations"]:
        for tr in a["clip"]["tracks"]:
            tracks[(a["path"], tr["name"])] = (a["clip"]["fps"], [k["time"] for k in tr["keys"]], [k["value"] for k in tr["keys"]])
    return out, Page(text), cmds, tracks, json.loads((out / "summary.json").read_text())


def _ik_times(out):
    from gaitopt.io import read_storage

    return read_storage(out / "ik.mot").times


def test_replay_is_self_contained_and_its_payload_decodes(replay):
    out, page, cmds, tracks, summary = replay
    assert_self_contained(page, out, "replay.html")
    assert {c["type"] for c in cmds} >= {"set_object", "set_transform", "set_animation"}
    assert all(isinstance(c.get("path"), str) for c in cmds if c["type"] != "set_animation")
    # one timeline: the skeleton and every visibility track have the frames 0..N-1 at one rate (no more frames
    # than the trial); other tracks (an arrow's pose) are keyed exactly on the frames where their object is visible
    fps = {f for f, _, _ in tracks.values()}
    assert len(fps) == 1, f"tracks at several rates {fps}"
    full = {k: t for (path, name), (_, t, _) in tracks.items() for k in [(path, name)] if path.startswith("/skeleton/") or name == ".visible"}
    N = len(tracks[("/skeleton/pelvis", ".position")][1])
    bad = [k for k, t in full.items() if t != list(range(N))]
    assert not bad, f"tracks not on the frames 0..{N - 1}: {bad[:5]}"
    T = len(_ik_times(out))
    assert 2 <= N <= T and summary["n_frames"] == T
    for (path, name), (_, t, _) in tracks.items():
        if (path, name) in full:
            continue
        assert (path, ".visible") in tracks, f"{path}{name} is animated but has no visibility track"
        _, vt, vis = tracks[(path, ".visible")]
        assert t == [k for k, v in zip(vt, vis) if v], f"{path}{name} is keyed on other frames than those it is visible on"


def test_replay_animates_every_body_and_each_grf(replay):
    from gaitopt.model import load_model

    out, _, cmds, tracks, summary = replay
    model = load_model(summary["model"]["model"])
    plant = model.plant
    from pydrake.multibody.tree import BodyIndex

    massive = {plant.get_body(BodyIndex(i)).name() for i in range(plant.num_bodies())
               if plant.get_body(BodyIndex(i)).default_mass() > 0 and i != plant.world_body().index()}
    skeleton = {p.split("/")[2] for p, _ in tracks if p.startswith("/skeleton/")}
    assert skeleton == massive, f"animated bodies {sorted(skeleton ^ massive)} differ from the model's massive bodies"
    for b in massive:  # each body moves with position and orientation
        assert {(f"/skeleton/{b}", ".position"), (f"/skeleton/{b}", ".quaternion")} <= set(tracks), b
    # one arrow per foot and GRF source of the run
    sources = {s.split("_", 1)[1] for s in summary["stages_run"] if s.startswith("grf_")}
    arrows = {tuple(p.split("/")[2:4]) for p, _ in tracks if p.startswith("/grf/")}
    assert arrows == {(s, side) for s in sources for side in ("r", "l")}, arrows
    markers = {p for p, _ in tracks if p.startswith("/markers/")}
    assert len(markers) >= 3 and len(markers) == len({c["path"] for c in cmds if c["type"] == "set_object" and c["path"].startswith("/markers/")})


def test_replay_plays_in_real_time(replay):
    out, _, _, tracks, _ = replay
    t = _ik_times(out)
    (fps,) = {f for f, _, _ in tracks.values()}
    N = len(tracks[("/skeleton/pelvis", ".position")][1])
    assert (N - 1) / fps == pytest.approx(t[-1] - t[0], abs=1.0 / fps), f"{N} frames at {fps} fps for a {t[-1] - t[0]:.2f} s trial"
    assert math.isfinite(fps)
