"""Open a page in a real headless Chromium and ask it what loaded (DevTools protocol over a pipe, stdlib only).

`chromium --remote-debugging-pipe` reads JSON commands on fd 3 and answers on fd 4, each message ended by
NUL; no websocket library and no network port are needed. `page_media(path)` loads the file, waits (in
the page, for up to `timeout_s`) until every image has finished and every video has its current frame or
an error, and returns what each element reached.
"""
from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str:
    """The browser's path; skip without one, fail when CI=true (.ci/run installs Debian's chromium)."""
    for name in NAMES:
        path = shutil.which(name)
        if path:
            return path
    msg = "no chromium on PATH (Debian: apt-get install chromium)"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg + " (CI=true: the browser test must not skip; .ci/run installs it)")
    pytest.skip(msg)


# Waits for a condition, not a fixed time: resolves as soon as nothing is pending (or at the deadline).
_CHECK = """
(async () => {
  const deadline = Date.now() + %(timeout_ms)d;
  const imgs = [...document.images], vids = [...document.querySelectorAll('video')];
  for (const v of vids) { v.muted = true; const p = v.play(); if (p) p.catch(() => {}); }
  const pending = () => imgs.some(i => !i.complete) || vids.some(v => v.readyState < 2 && !v.error);
  while (pending() && Date.now() < deadline) await new Promise(r => setTimeout(r, 50));
  return {
    timed_out: pending(),
    images: imgs.map(i => ({src: i.getAttribute('src'), complete: i.complete, width: i.naturalWidth})),
    videos: vids.map(v => ({src: v.getAttribute('src'), readyState: v.readyState,
                            error: v.error ? v.error.code : null, width: v.videoWidth})),
  };
})()
"""


def _high(fd: int) -> int:
    import fcntl

    new = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
    os.close(fd)
    return new


class _Pipe:
    def __init__(self, exe: str, profile: str):
        cmd_r, self._cmd_w = os.pipe()   # we write commands, chromium reads them on fd 3
        self._out_r, out_w = os.pipe()   # chromium writes on fd 4, we read
        # the child's ends above fd 9, so putting them on 3 and 4 cannot overwrite one with the other
        cmd_r, out_w = (_high(fd) for fd in (cmd_r, out_w))
        args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--remote-debugging-pipe",
                "--no-first-run", "--no-default-browser-check", "--autoplay-policy=no-user-gesture-required",
                f"--user-data-dir={profile}", "about:blank"]
        # bash puts our pipe ends on fds 3 and 4, where chromium expects them (dash reads one digit only)
        self.proc = subprocess.Popen(["bash", "-c", f'exec "$@" 3<&{cmd_r} 4>&{out_w}', "bash", *args],
                                     pass_fds=(cmd_r, out_w), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(cmd_r)
        os.close(out_w)
        self._buf = b""
        self._id = 0
        self._events: list[dict] = []  # events that arrived while waiting for a reply

    def send(self, method: str, params: dict | None = None, session: str | None = None, timeout_s: float = 120):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self.receive(timeout_s)
            if "method" in reply:
                self._events.append(reply)
            elif reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def wait_event(self, name: str, timeout_s: float = 120) -> dict:
        for i, msg in enumerate(self._events):
            if msg.get("method") == name:
                return self._events.pop(i)
        while True:
            msg = self.receive(timeout_s)
            if msg.get("method") == name:
                return msg

    def receive(self, timeout_s: float) -> dict:
        end = time.monotonic() + timeout_s
        while b"\0" not in self._buf:
            left = end - time.monotonic()
            if left <= 0 or not select.select([self._out_r], [], [], left)[0]:
                raise TimeoutError(f"chromium said nothing for {timeout_s:.0f} s")
            chunk = os.read(self._out_r, 1 << 16)
            if not chunk:
                raise RuntimeError(f"chromium exited (code {self.proc.poll()})")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def close(self) -> None:
        try:
            os.write(self._cmd_w, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
        except OSError:
            pass
        os.close(self._cmd_w)
        os.close(self._out_r)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def page_media(html: Path, timeout_s: float = 90.0) -> dict:
    """Load `html` (file://) in headless Chromium; what its images and videos reached (see module doc)."""
    exe = find_chromium()
    with tempfile.TemporaryDirectory() as profile:
        pipe = _Pipe(exe, profile)
        try:
            target = pipe.send("Target.createTarget", {"url": "about:blank"})["targetId"]
            session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            pipe.send("Page.enable", session=session)
            pipe.send("Page.navigate", {"url": Path(html).resolve().as_uri()}, session=session)
            pipe.wait_event("Page.loadEventFired", timeout_s)
            res = pipe.send("Runtime.evaluate", {"expression": _CHECK % {"timeout_ms": int(timeout_s * 1000)},
                                                 "awaitPromise": True, "returnByValue": True},
                            session=session, timeout_s=timeout_s + 30)
            if "exceptionDetails" in res:
                raise RuntimeError(f"page script failed: {res['exceptionDetails']}")
            return res["result"]["value"]
        finally:
            pipe.close()
