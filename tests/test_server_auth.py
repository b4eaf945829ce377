"""Tokens: 401 without or with a wrong one and nothing stored; the read token cannot write."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from server_fixtures import READ, READ_AUTH, WRITE, client, messages, phone, settings
from starlette.websockets import WebSocketDisconnect

from server.app import create_app

URL = "/api/v1/ingest/sensorlogger"


@pytest.mark.parametrize("headers", [{"authorization": ""}, {"authorization": "Bearer wrong"}])
def test_missing_or_wrong_token_is_401_and_nothing_is_stored(tmp_path, headers):
    (m,) = messages(phone(), 1)
    with client(tmp_path) as c:
        r = c.post(URL, json=m, headers=headers)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        r = c.post(URL + "?token=wrong", json=m, headers=headers)
        assert r.status_code == 401
        assert c.app.state.store.counts()["phone_messages"] == 0
        assert c.get("/api/v1/persons", headers=headers).status_code == 401


def test_token_in_the_url_is_accepted_for_sensor_logger(tmp_path):
    (m,) = messages(phone(), 1)
    with client(tmp_path) as c:
        r = c.post(f"{URL}?token={WRITE}", json=m, headers={"authorization": ""})
        assert r.status_code == 200 and r.json()["stored"] is True


def test_read_token_reads_but_cannot_write(tmp_path):
    (m,) = messages(phone(), 1)
    with client(tmp_path) as c:
        assert c.get("/api/v1/persons", headers=READ_AUTH).status_code == 200
        assert c.post(URL, json=m, headers=READ_AUTH).status_code == 403
        assert c.put("/api/v1/persons/bob", json={"name": "Bob"}, headers=READ_AUTH).status_code == 403
        assert c.app.state.store.counts()["phone_messages"] == 0


def test_stream_refuses_a_wrong_token(tmp_path):
    with TestClient(create_app(settings(tmp_path))) as c:  # no default Authorization header
        with (
            pytest.raises(WebSocketDisconnect),
            c.websocket_connect("/api/v1/stream/positions?token=nope") as ws,
        ):
            ws.receive_text()
        with c.websocket_connect(f"/api/v1/stream/positions?token={READ}"):
            pass


def test_tokens_are_generated_into_the_data_folder_once(tmp_path, capsys):
    s = settings(tmp_path, token=None, read_token=None).with_tokens()
    assert s.token and s.read_token and s.token != s.read_token
    assert (tmp_path / "data" / "token").read_text().strip() == s.token
    again = settings(tmp_path, token=None, read_token=None).with_tokens()
    assert (again.token, again.read_token) == (s.token, s.read_token)
    assert s.token in capsys.readouterr().out
