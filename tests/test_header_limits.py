"""Request header limits of a real `mrs serve` (httptools under uvicorn): 431 for a head too large or with too
many fields, answered before the head ends and without the API's memory growing; normal requests unchanged."""

from __future__ import annotations

import socket
import time
from pathlib import Path
from typing import Iterator

import httpx
import pytest

from solver import api

from harness import ServiceProcess

LIMIT = 64 * 1024  # the defaults: MRS_MAX_HEADER_BYTES, MRS_MAX_HEADERS
MAX_HEADERS = 100


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    folder = tmp_path_factory.mktemp("headers")
    with ServiceProcess(f"sqlite:///{folder / 'mrs.db'}", folder / "serve.log", workers=0) as service:
        yield service


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def _status_line(sock: socket.socket) -> bytes:
    answer = b""
    while b"\r\n" not in answer:
        chunk = sock.recv(4096)
        if not chunk:
            break
        answer += chunk
    return answer.split(b"\r\n", 1)[0]


def test_a_100_mb_authorization_header_gets_431_before_it_ends_and_memory_stays_flat(
        service: ServiceProcess) -> None:
    before = _rss_mb(service.pid)
    started = time.monotonic()
    sent = 0
    with socket.create_connection(("127.0.0.1", service.port), timeout=10) as sock:
        sock.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer ")
        chunk = b"a" * (1 << 20)
        try:
            for _ in range(100):  # the head never ends: a server reading it in full would never answer
                sock.sendall(chunk)
                sent += len(chunk)
        except OSError:
            pass  # the server closed the connection after its answer and the linger
        status = _status_line(sock)
    assert status == b"HTTP/1.1 431 Request Header Fields Too Large", status
    elapsed = time.monotonic() - started
    grown = _rss_mb(service.pid) - before
    print(f"\n431 after {elapsed:.2f} s, {sent / 2**20:.0f} MiB sent, API RSS {grown:+.1f} MiB")
    assert grown < 10, f"the API's memory grew by {grown:.1f} MiB"
    assert httpx.get(f"{service.url}/health").status_code == 200


def test_an_oversized_header_from_httpx_gets_the_431_json_naming_the_header(service: ServiceProcess) -> None:
    with service.client() as client:
        response = client.get("/jobs", headers={"Authorization": "Bearer " + "a" * (2 * LIMIT)})
    assert response.status_code == 431
    (item,) = response.json()["detail"]
    assert item["field"] == "header" and "MRS_MAX_HEADER_BYTES" in item["msg"]


def test_a_head_over_the_limit_within_one_read_gets_431(service: ServiceProcess) -> None:
    headers = {f"x-pad-{i}": "b" * 1000 for i in range(70)}  # 70 fields, about 71 KB
    with service.client() as client:
        response = client.get("/health", headers=headers)
    assert response.status_code == 431 and "MRS_MAX_HEADER" in response.text


@pytest.mark.parametrize("count", [MAX_HEADERS + 1, 10_000])
def test_too_many_header_fields_get_431(service: ServiceProcess, count: int) -> None:
    fields = b"".join(b"x-%d: y\r\n" % i for i in range(count))
    with socket.create_connection(("127.0.0.1", service.port), timeout=10) as sock:
        sock.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n" + fields + b"\r\n")
        assert _status_line(sock) == b"HTTP/1.1 431 Request Header Fields Too Large"
    with service.client() as client:
        response = client.get("/health", headers=[(f"x-{i}", "y") for i in range(count)])
    assert response.status_code == 431 and "MRS_MAX_HEADERS" in response.json()["detail"][0]["msg"]


def test_normal_requests_keep_working_on_one_connection(service: ServiceProcess) -> None:
    problem = api.example(n_frames=21, muscles=3)
    padding = {f"x-ok-{i}": "c" * 300 for i in range(80)}  # 80 fields of 24 KB: under both limits
    with service.client() as client:
        for _ in range(3):  # keep-alive: each head is counted from the end of the previous one
            assert client.get("/health", headers=padding).status_code == 200
            created = client.post("/jobs", json={"problem": problem, "method": "static",
                                                 "options": {}, "max_attempts": 1}, headers=padding)
            assert created.status_code == 202, created.text
            big = client.post("/jobs", content=b"{" + b" " * 2_000_000 + b"}",
                              headers={"content-type": "application/json"})
            assert big.status_code == 422  # a 2 MB body is no header: refused for what it says, not its size
            assert client.get(f"/jobs/{created.json()['id']}").json()["status"] == "queued"
        assert client.get("/health").status_code == 200
