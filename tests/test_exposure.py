"""No open door: a server beyond loopback makes a token unless told not to, and TLS serves the
API, the websocket, the panel and the Foxglove server."""

from __future__ import annotations

import json
import shutil
import ssl
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from pagekit import T
from serverutil import app_of, running_server
from websockets.sync.client import connect

from stribeck.bench.subprocess_server import free_port
from stribeck.core.errors import StribeckError
from stribeck.server.exposure import Tls, door_for, is_loopback

HERE = Path(__file__).resolve().parent
SELF_SIGNED = ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=127.0.0.1"]
SELF_SIGNED += ["-addext", "subjectAltName=IP:127.0.0.1"]
"""the self-signed pair of docs/api.md, for 127.0.0.1"""


def _beyond_loopback(*args: str) -> dict:
    """``stribeck serve --host 0.0.0.0 ARGS`` in a network namespace of its own (nothing outside
    it can reach it): what it printed and how it answered ``POST /api/stop``."""
    if shutil.which("unshare") is None:
        pytest.fail("util-linux's unshare is needed")
    cmd = ["unshare", "-rn", sys.executable, str(HERE / "netns_serve.py"), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_loopback_is_told_apart_from_the_network():
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.0.0.2", "::1", "[::1]", "localhost", "LOCALHOST"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "::", "192.168.1.5", "10.0.0.1", "rig.lab", ""))
    assert door_for("127.0.0.1", None, False).token is None
    made = door_for("0.0.0.0", None, False)
    assert made.made and len(made.token) >= 32 and made.token != door_for("0.0.0.0", None, False).token
    assert door_for("0.0.0.0", None, True).token is None
    assert door_for("0.0.0.0", "given", False).token == "given"


def test_a_server_on_the_network_without_a_token_makes_one_and_prints_it():
    seen = _beyond_loopback()
    token, said = seen["token"], "\n".join(seen["said"])
    assert token and f"/api/stop?token={token}" in said and f"/ws?token={token}" in said, said
    assert "commands need the token" in said
    assert seen["answers"] == {"bare": 401, "query": 200, "bearer": 200, "wrong": 401}


def test_a_server_on_the_network_told_to_go_without_a_token_warns():
    seen = _beyond_loopback("--allow-no-token")
    assert seen["token"] is None and seen["answers"] == {"bare": 200}
    assert any("WARNING" in ln and "no token" in ln for ln in seen["said"]), seen["said"]


def test_a_given_token_is_used_and_not_printed():
    seen = _beyond_loopback("--token", "lab-secret-7")
    assert seen["token"] is None and seen["answers"] == {"bare": 401}
    assert not any("lab-secret-7" in ln for ln in seen["said"])


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> tuple[Path, Path, Path]:
    """A self-signed certificate for 127.0.0.1, its key, and a key of another pair."""
    d = tmp_path_factory.mktemp("tls")
    for name in ("a", "b"):
        out = ["-keyout", f"{d}/{name}.key", "-out", f"{d}/{name}.pem"]
        subprocess.run([*SELF_SIGNED, *out], check=True, capture_output=True)
    return d / "a.pem", d / "a.key", d / "b.key"


def test_tls_files_that_do_not_pair_are_refused_before_anything_starts(pair, tmp_path):
    cert, key, other = pair
    with pytest.raises(StribeckError, match="the key is not the certificate's"):
        Tls.from_args(str(cert), str(other))
    with pytest.raises(StribeckError, match="needs both"):
        Tls.from_args(str(cert), None)
    with pytest.raises(StribeckError, match="no file"):
        Tls.from_args(str(tmp_path / "none.pem"), str(key))
    cli = [sys.executable, "-m", "stribeck.cli", "serve", "--ssl-certfile", str(cert), "--ssl-keyfile", str(other)]
    done = subprocess.run(cli, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "the key is not the certificate's" in done.stderr


def test_the_api_the_websocket_the_panel_and_foxglove_serve_tls(pair, tmp_path, browser):
    cert, key, _ = pair
    trust = ssl.create_default_context(cafile=str(cert))
    tls = Tls(cert, key)
    with running_server(tmp_path, token="T", tls=tls, panel_port=free_port(), foxglove_port=0) as (base, server):
        state = app_of(server).state
        https = base.replace("http://", "https://")
        assert httpx.get(f"{https}/api/state", verify=trust).status_code == 200
        assert httpx.post(f"{https}/api/stop", headers={"Authorization": "Bearer T"}, verify=trust).status_code == 200
        with pytest.raises(httpx.HTTPError):
            httpx.get(f"{base}/api/state")  # plain http to a TLS port gets no answer
        ws_url = https.replace("https://", "wss://")
        with connect(f"{ws_url}/ws?token=T", ssl=trust) as ws:
            assert json.loads(ws.recv(timeout=10))["type"] in ("hello", "frame")
            ws.send(json.dumps({"type": "command", "id": 1, "body": {"op": "stop"}}))
            replies = [json.loads(ws.recv(timeout=10)) for _ in range(60)]
            assert any(r.get("type") == "ack" and r.get("id") == 1 for r in replies)
        fox = f"wss://127.0.0.1:{state.foxglove.port}"
        with connect(fox, ssl=trust, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as fc:
            assert json.loads(fc.recv(timeout=10))["op"] == "serverInfo"
        page = browser._browser.new_page(ignore_https_errors=True)
        try:
            page.goto(f"https://127.0.0.1:{state.panel.port}")
            page.get_by_text("simulated robot drive with friction").wait_for(timeout=T)  # came over wss
        finally:
            page.context.close()
