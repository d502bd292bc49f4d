"""Run inside a network namespace of its own (``unshare -rn``): ``stribeck serve`` on 0.0.0.0,
which there reaches nothing but this namespace's loopback, and what it said and answered, as
one JSON object on stdout. Arguments: the serve command's extra options."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time

import httpx

PORT = 18000


def lines_until_quiet(proc, quiet_s: float = 1.5, limit_s: float = 60.0) -> list[str]:
    """The server's stdout lines up to its API line and then until it is quiet for ``quiet_s``
    (read by a thread: a select on the pipe misses lines already in the reader's buffer)."""
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(ln.rstrip("\n")) for ln in proc.stdout], daemon=True).start()
    out, deadline = [], time.monotonic() + limit_s
    while time.monotonic() < deadline:
        started = any(line.startswith("stribeck: API on") for line in out)
        try:
            out.append(lines.get(timeout=quiet_s if started else 1.0))
        except queue.Empty:
            if started or proc.poll() is not None:
                return out
    return out


def main() -> None:
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    folder = tempfile.mkdtemp()
    cmd = [sys.executable, "-m", "stribeck.cli", "serve", "--host", "0.0.0.0", "--port", str(PORT)]
    cmd += ["--no-panel", "--no-foxglove", "--recordings", f"{folder}/r", "--paramsets", f"{folder}/p", *sys.argv[1:]]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        said = lines_until_quiet(proc)
        base = f"http://127.0.0.1:{PORT}"
        token = next((ln.rsplit(": ", 1)[-1] for ln in said if "so the server made one" in ln), None)
        answers = {"bare": httpx.post(f"{base}/api/stop").status_code}
        if token:
            answers["query"] = httpx.post(f"{base}/api/stop", params={"token": token}).status_code
            answers["bearer"] = httpx.post(f"{base}/api/stop", headers={"Authorization": f"Bearer {token}"}).status_code
            answers["wrong"] = httpx.post(f"{base}/api/stop", params={"token": token + "x"}).status_code
        print(json.dumps({"said": said, "token": token, "answers": answers}))
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)


if __name__ == "__main__":
    main()
