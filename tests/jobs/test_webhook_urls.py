"""Webhook destinations: what is refused, with which code (no network needed)."""

from __future__ import annotations

import pytest

from jobs.networks import parse_networks
from jobs.webhooks import WebhookURLError, check_url, embedded_ipv4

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


# IPv4 carried inside IPv6: each form reaches its IPv4 host (through the kernel, a
# translator or a tunnel), so the IPv4 rules apply to what it embeds
@pytest.mark.parametrize("host", [
    "[64:ff9b::7f00:1]",         # RFC 6052 2.1 NAT64 well-known prefix: 127.0.0.1
    "[64:ff9b::a9fe:a9fe]",      # ... 169.254.169.254 (metadata)
    "[64:ff9b::a00:1]",          # ... 10.0.0.1
    "[64:ff9b:1::a9fe:a9fe]",    # RFC 8215 local-use NAT64, /96 layout
    "[64:ff9b:1:a9fe:a9:fe00::]",  # ... RFC 6052 2.2 /48 layout: 169.254.169.254
    "[2002:7f00:1::]",           # RFC 3056 6to4: 2002:V4ADDR::/48, 127.0.0.1
    "[2002:a9fe:a9fe::]",        # ... 169.254.169.254
    "[2002:c0a8:1::1]",          # ... 192.168.0.1
    "[::7f00:1]",                # RFC 4291 2.5.5.1 IPv4-compatible: 127.0.0.1
    "[::a9fe:a9fe]",             # ... 169.254.169.254
    "[::127.0.0.1]",             # ... the same, dotted
    "[::ffff:0:a9fe:a9fe]",      # RFC 2765 2.1 SIIT IPv4-translated: 169.254.169.254
    "[::ffff:0:7f00:1]",         # ... 127.0.0.1
    "[::ffff:a9fe:a9fe]",        # RFC 4291 2.5.5.2 IPv4-mapped: 169.254.169.254
    "[::ffff:7f00:1]",           # ... 127.0.0.1
    # RFC 4380 4 Teredo: server 65.54.227.120, client 127.0.0.1 (bits inverted)
    "[2001:0:4136:e378:8000:63bf:80ff:fffe]",
    "[fec0::1]",                 # RFC 3879 site-local (deprecated; still refused)
    "[fec0:1:2::3]",
    "[feff::1]",                 # ... the top of fec0::/10
])
def test_ipv6_embedding_an_ipv4_is_judged_by_it(host: str) -> None:
    with pytest.raises(WebhookURLError) as ei:
        check_url(f"http://{host}/hook", [])
    assert ei.value.code == "webhook-destination-refused"


@pytest.mark.parametrize(("addr", "v4s", "translated"), [
    ("64:ff9b::808:808", ["8.8.8.8"], True),
    ("::ffff:0:808:808", ["8.8.8.8"], True),
    ("::808:808", ["8.8.8.8"], True),
    ("2002:808:808::1", ["8.8.8.8"], False),
    ("2001:0:4136:e378:8000:63bf:3fff:fdd2", ["65.54.227.120", "192.0.2.45"], False),
    # RFC 6052 2.2 layouts /48, /56, /64, /96 (bits 64-71 are the reserved octet u)
    ("64:ff9b:1:a9fe:a9:fe00::", ["169.254.169.254", "254.169.254.0", "169.254.0.0",
                                  "0.0.0.0"], True),
    ("2001:4860:4860::8888", [], False),
])
def test_embedded_ipv4_decoding(addr: str, v4s: list[str], translated: bool) -> None:
    import ipaddress

    got, is_translated = embedded_ipv4(ipaddress.IPv6Address(addr))
    assert [str(a) for a in got] == v4s and is_translated is translated


@pytest.mark.parametrize("url", [
    "http://[2001:4860:4860::8888]/hook",   # a public IPv6
    "http://[2606:4700:4700::1111]/hook",
    "http://8.8.8.8/hook",                  # a public IPv4
    "http://[::ffff:8.8.8.8]/hook",         # and public IPv4 in IPv6 forms
    "http://[64:ff9b::808:808]/hook",
    "http://[2002:808:808::1]/hook",
])
def test_public_destinations_stay_allowed(url: str) -> None:
    assert check_url(url, [])[2]


def test_allowed_networks_judge_the_embedded_ipv4() -> None:
    assert check_url("http://[64:ff9b::7f00:1]/hook", LOOPBACK)[2] == ["64:ff9b::7f00:1"]
    with pytest.raises(WebhookURLError):  # an IPv6 range does not open IPv4 hosts
        check_url("http://[64:ff9b::a9fe:a9fe]/hook", parse_networks("64:ff9b::/96"))
    with pytest.raises(WebhookURLError):  # a tunnel: the relay itself must be listed too
        check_url("http://[2002:7f00:1::]/hook", LOOPBACK)


# the loopback host in every spelling we know: IPv4 shorthand, integer, octal and hex
# forms (inet_aton), names, and the IPv6 spellings
LOOPBACK_ENCODINGS = [
    "127.0.0.1", "127.1", "127.0.1", "127.000.000.001", "127.255.255.254", "2130706433",
    "0x7f000001", "0x7f.0.0.1", "0x7f.1", "017700000001", "0177.0.0.1", "0177.1",
    "localhost", "localhost.", "LOCALHOST", "[::1]", "[0:0:0:0:0:0:0:1]",
    "[0000:0000:0000:0000:0000:0000:0000:0001]", "[::ffff:127.0.0.1]", "[::ffff:7f00:1]",
    "[0:0:0:0:0:ffff:127.0.0.1]", "[::ffff:0:127.0.0.1]", "[::127.0.0.1]",
    "[64:ff9b::127.0.0.1]", "[2002:7f00:1::1]", "[::0:1]",
    "0.0.0.0", "0", "[::]", "127.0.0.1:80",
]


@pytest.mark.parametrize("host", LOOPBACK_ENCODINGS)
def test_loopback_encodings_are_refused(host: str) -> None:
    with pytest.raises(WebhookURLError) as ei:
        check_url(f"http://{host}/hook", [])
    assert ei.value.code in ("webhook-destination-refused", "webhook-host-unresolvable")


def test_destinations_records_and_schedule_import_no_http_client() -> None:
    """The settings and the job store import these: they must stay light."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys, jobs.webhooks, jobs.webhooks.destinations, jobs.webhooks.store, "
            "jobs.webhooks.schedule; from jobs.webhooks import Network, parse_networks, "
            "WebhookRecord; WebhookRecord(tenant='t', url='u', "
            "events=['job.failed']); print(sorted({m.split('.')[0] for m in sys.modules} "
            "& {'httpx', 'standardwebhooks', 'httpcore'}))")
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root, env={**os.environ, "PYTHONPATH": str(root)})
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
