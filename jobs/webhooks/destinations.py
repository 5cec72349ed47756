"""Webhook destinations: which URLs and addresses a delivery may go to (the SSRF check).

Destinations must resolve only to addresses in ``LINEUP_WEBHOOK_ALLOWED_NETWORKS``
(comma-separated CIDRs; empty = public addresses only, so loopback, private, link-local,
site-local and metadata ranges are refused). The check runs when a webhook is
registered (422) and again before every attempt, and the request goes to the checked
address (the ``Host`` header and TLS SNI keep the name), so DNS re-binding cannot
redirect it.

**IPv4 inside IPv6.** Several IPv6 forms carry an IPv4 address and reach it (through
the kernel, a translator or a tunnel), so ``[64:ff9b::7f00:1]`` is 127.0.0.1 and
``[::ffff:0:a9fe:a9fe]`` is the metadata address. Every such address is unwrapped and
the IPv4 rules apply to what it embeds (:func:`embedded_ipv4`):

- IPv4-mapped ``::ffff:0:0/96`` (RFC 4291 2.5.5.2): bits 96-127;
- SIIT IPv4-translated ``::ffff:0:0:0/96`` (RFC 2765 2.1, RFC 6145): bits 96-127;
- IPv4-compatible ``::/96`` (RFC 4291 2.5.5.1, deprecated): bits 96-127;
- NAT64 well-known prefix ``64:ff9b::/96`` (RFC 6052 2.1): bits 96-127;
- NAT64 local-use ``64:ff9b:1::/48`` (RFC 8215): the operator may use any RFC 6052 2.2
  prefix length inside it (/48, /56, /64, /96), so every layout is decoded and each
  must pass (in the public-only default this refuses the whole local-use range, which
  IANA lists as not globally reachable);
- 6to4 ``2002::/16`` (RFC 3056 2): bits 16-47;
- Teredo ``2001::/32`` (RFC 4380 4): the server in bits 32-63 and the client in bits
  96-127, inverted.

A *translated* address (the first five) is judged by its IPv4 alone; a *tunnelled*
one (6to4, Teredo) by its IPv4 addresses and by itself. Site-local ``fec0::/10``
(deprecated by RFC 3879, still routed inside some sites) is refused like private space.

Nothing here imports an HTTP client or the signing library (the settings import it).
"""

from __future__ import annotations

import ipaddress
import socket
from urllib.parse import urlsplit

from jobs.networks import Network

MAX_URL_LENGTH = 2048

IPAddress = ipaddress.IPv4Address | ipaddress.IPv6Address

_V6 = ipaddress.IPv6Network
#: translated forms: prefix -> the bit offsets (from the left, of 128) where the 32
#: IPv4 bits may sit; an address is refused unless every candidate passes
_TRANSLATED: tuple[tuple[ipaddress.IPv6Network, tuple[tuple[int, ...], ...]], ...] = (
    (_V6("::ffff:0:0/96"), ((96,),)),       # RFC 4291 2.5.5.2 IPv4-mapped
    (_V6("::ffff:0:0:0/96"), ((96,),)),     # RFC 2765 2.1 / RFC 6145 IPv4-translated
    (_V6("::/96"), ((96,),)),               # RFC 4291 2.5.5.1 IPv4-compatible
    (_V6("64:ff9b::/96"), ((96,),)),        # RFC 6052 2.1 NAT64 well-known prefix
    # RFC 8215: the operator picks any RFC 6052 prefix length inside the /48; RFC 6052
    # 2.2 lays the IPv4 bits out around the reserved octet u (bits 64-71) for each
    (_V6("64:ff9b:1::/48"), ((48, 72), (56, 72), (72,), (96,))),
)
#: RFC 6052 2.2: with the IPv4 split around bits 64-71, the part before holds this
#: many bits for a prefix ending at bit ``start``
_SPLIT_BEFORE = {48: 16, 56: 8}
_TEREDO = _V6("2001::/32")                  # RFC 4380 4
_SIXTOFOUR = _V6("2002::/16")               # RFC 3056 2
_SITE_LOCAL = _V6("fec0::/10")              # RFC 3879 (deprecated, refused)


class WebhookURLError(ValueError):
    """A webhook destination that is refused; ``code`` is the problem code."""

    def __init__(self, code: str, detail: str) -> None:
        super().__init__(detail)
        self.code = code
        self.detail = detail


def _bits(n: int, start: int, length: int) -> int:
    """``length`` bits of the 128-bit ``n`` from bit ``start`` (0 = the leftmost)."""
    return (n >> (128 - start - length)) & ((1 << length) - 1)


def _nat64_candidates(n: int, layouts: tuple[tuple[int, ...], ...]) -> list[int]:
    out = []
    for layout in layouts:
        if len(layout) == 1:
            out.append(_bits(n, layout[0], 32))
        else:  # split around the u octet: `before` bits, then the rest after bit 72
            start, after = layout
            before = _SPLIT_BEFORE[start]
            out.append((_bits(n, start, before) << (32 - before))
                       | _bits(n, after, 32 - before))
    return out


def embedded_ipv4(ip: ipaddress.IPv6Address) -> tuple[list[ipaddress.IPv4Address], bool]:
    """The IPv4 addresses ``ip`` carries and whether it is *translated*.

    ``([], False)`` for an ordinary IPv6 address; ``([v4, ...], True)`` for a form that
    *is* its IPv4 host (mapped, SIIT, compatible, NAT64); ``([v4, ...], False)`` for a
    tunnel endpoint (6to4: the relay; Teredo: the server and the client).
    """
    n = int(ip)
    for net, layouts in _TRANSLATED:
        if ip in net:
            return [ipaddress.IPv4Address(v) for v in _nat64_candidates(n, layouts)], True
    if ip in _SIXTOFOUR:  # RFC 3056 2: 2002:V4ADDR::/48
        return [ipaddress.IPv4Address(_bits(n, 16, 32))], False
    if ip in _TEREDO:  # RFC 4380 4: server in bits 32-63, client obfuscated (XOR) last
        return [ipaddress.IPv4Address(_bits(n, 32, 32)),
                ipaddress.IPv4Address(_bits(n, 96, 32) ^ 0xFFFFFFFF)], False
    return [], False


def _public(ip: IPAddress) -> bool:
    if not ip.is_global or ip.is_multicast:
        return False
    return not (isinstance(ip, ipaddress.IPv6Address) and ip in _SITE_LOCAL)


def address_allowed(addr: str, networks: list[Network]) -> bool:
    """Whether a delivery may go to ``addr`` (``networks`` empty: public only)."""
    ip = ipaddress.ip_address(addr.split("%", 1)[0])
    judged: list[IPAddress] = [ip]
    if isinstance(ip, ipaddress.IPv6Address):
        v4s, translated = embedded_ipv4(ip)
        judged = [*v4s] if translated else [ip, *v4s]
    if networks:
        return all(any(a in net for net in networks) for a in judged)
    return all(_public(a) for a in judged)


def resolve(host: str, port: int) -> list[str]:
    """Every address ``host`` resolves to (an IP literal resolves to itself)."""
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    return sorted({str(info[4][0]) for info in infos})


def check_url(url: str, networks: list[Network]) -> tuple[str, int, list[str]]:
    """Check a destination; returns ``(host, port, addresses)``.

    Raises:
        WebhookURLError: too long, not http(s), credentials in it, no host, does not
            resolve, or an address outside ``networks`` (public-only when empty).
    """
    if len(url) > MAX_URL_LENGTH:
        raise WebhookURLError("webhook-url-too-long",
                              f"the URL has {len(url)} characters; at most {MAX_URL_LENGTH}")
    try:
        parts = urlsplit(url)
        port = parts.port or (443 if parts.scheme == "https" else 80)
    except ValueError:  # urllib's words ("Port out of range 0-65535") are not the user's
        raise WebhookURLError("invalid-webhook-url", "not a URL: it cannot be read (a port "
                              "must be a number from 1 to 65535, an IPv6 host goes in "
                              "[brackets])") from None
    if parts.scheme not in ("http", "https"):
        raise WebhookURLError("webhook-url-scheme",
                              f"scheme {parts.scheme!r} is not http or https")
    if parts.username or parts.password:
        raise WebhookURLError("invalid-webhook-url", "credentials in a webhook URL are refused; "
                              "authenticate the request by its signature")
    host = parts.hostname
    if not host:
        raise WebhookURLError("invalid-webhook-url", "the URL has no host")
    try:
        addrs = resolve(host, port)
    except (OSError, UnicodeError):
        raise WebhookURLError("webhook-host-unresolvable",
                              f"{host!r} does not resolve to an address") from None
    refused = [a for a in addrs if not address_allowed(a, networks)]
    if refused or not addrs:
        where = ("public addresses only" if not networks
                 else "LINEUP_WEBHOOK_ALLOWED_NETWORKS=" + ",".join(map(str, networks)))
        raise WebhookURLError(
            "webhook-destination-refused",
            f"{host!r} resolves to {', '.join(refused) or 'nothing'}, outside the allowed "
            f"networks ({where})")
    return host, port, addrs
