"""Webhook destinations: what is refused, with which code (no network needed)."""

from __future__ import annotations

import pytest

from jobs.networks import parse_networks
from jobs.webhooks import WebhookURLError, check_url

LOOPBACK = parse_networks("127.0.0.0/8")


@pytest.mark.parametrize(("url", "code"), [
    ("http://127.0.0.1:9/hook", "webhook-destination-refused"),     # loopback
    ("http://localhost/hook", "webhook-destination-refused"),
    ("http://10.1.2.3/hook", "webhook-destination-refused"),        # RFC 1918
    ("http://192.168.0.10/hook", "webhook-destination-refused"),
    ("http://172.16.5.4/hook", "webhook-destination-refused"),
    ("http://169.254.169.254/latest/meta-data", "webhook-destination-refused"),  # metadata
    ("http://[::1]/hook", "webhook-destination-refused"),
    ("http://[fd00::1]/hook", "webhook-destination-refused"),       # unique local
    ("http://[::ffff:10.0.0.1]/hook", "webhook-destination-refused"),  # v4-mapped
    ("http://0.0.0.0/hook", "webhook-destination-refused"),
    ("http://224.0.0.1/hook", "webhook-destination-refused"),       # multicast
    ("ftp://8.8.8.8/hook", "webhook-url-scheme"),
    ("file:///etc/passwd", "webhook-url-scheme"),
    ("javascript:alert(1)", "webhook-url-scheme"),
    ("http://user:pw@8.8.8.8/hook", "invalid-webhook-url"),
    ("http:///nohost", "invalid-webhook-url"),
    ("http://8.8.8.8:99999/hook", "invalid-webhook-url"),
    ("https://8.8.8.8/" + "a" * 10_000, "webhook-url-too-long"),
])
def test_refused_by_default(url: str, code: str) -> None:
    with pytest.raises(WebhookURLError) as ei:
        check_url(url, [])
    assert ei.value.code == code and ei.value.detail


def test_public_addresses_pass_by_default() -> None:
    assert check_url("https://8.8.8.8/hook", [])[2] == ["8.8.8.8"]
    assert check_url("http://[2001:4860:4860::8888]:8080/x", [])[1:] == (
        8080, ["2001:4860:4860::8888"])


def test_allowed_networks_replace_the_public_default() -> None:
    assert check_url("http://127.0.0.1:8000/hook", LOOPBACK)[2] == ["127.0.0.1"]
    assert check_url("http://[::ffff:127.0.0.1]/hook", LOOPBACK)[2] == ["::ffff:127.0.0.1"]
    for url in ("http://8.8.8.8/hook", "http://10.0.0.1/hook"):  # only what is listed
        with pytest.raises(WebhookURLError):
            check_url(url, LOOPBACK)


def test_network_list_parsing() -> None:
    nets = parse_networks(" 127.0.0.0/8, ::1/128 ,10.0.0.5")
    assert [str(n) for n in nets] == ["127.0.0.0/8", "::1/128", "10.0.0.5/32"]
    assert parse_networks("") == []
