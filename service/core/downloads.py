"""``Content-Disposition`` for downloads, for any file name (RFC 6266 with RFC 5987).

An HTTP header is Latin-1 on the wire, so a name like ``車.obj`` cannot go into
``filename="..."`` as it is (Starlette raised ``UnicodeEncodeError``: a 500). RFC 6266
section 4.3 gives every name two forms: ``filename*=UTF-8''<percent-encoded>`` (the RFC
5987 ext-value, which user agents prefer) and before it an ASCII ``filename="..."``
for the few that do not read it.
"""

from __future__ import annotations

from urllib.parse import quote

#: RFC 5987 3.2.1 attr-char, apart from ALPHA / DIGIT: what stays unencoded
_ATTR_CHAR_PUNCT = "!#$&+-.^_`|~"


def _ascii_fallback(filename: str) -> str:
    """Printable ASCII only (others become ``_``); ``"`` and ``\\`` escaped as
    RFC 7230 quoted-pairs so the quoted-string stays one token."""
    out = []
    for c in filename:
        if c in '"\\':
            out.append("\\" + c)
        elif " " <= c <= "~":
            out.append(c)
        else:  # non-ASCII, CR, LF and other controls: never into a header
            out.append("_")
    return "".join(out)


def content_disposition(filename: str, disposition: str = "attachment") -> str:
    """``attachment; filename="<ASCII>"; filename*=UTF-8''<percent-encoded>``.

    >>> content_disposition("車.obj")
    'attachment; filename="_.obj"; filename*=UTF-8\\'\\'%E8%BB%8A.obj'
    """
    name = filename or "download"
    encoded = quote(name, safe=_ATTR_CHAR_PUNCT, encoding="utf-8")
    return f"{disposition}; filename=\"{_ascii_fallback(name)}\"; filename*=UTF-8''{encoded}"
